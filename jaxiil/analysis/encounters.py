"""When and where the first encounter happens, and signals aligned to it.

"Aligned to the encounter" means re-indexing each episode's steps by their offset from its
`encounter_step`, so offset 0 is the first step with contact; steps that did not happen are NaN.
"""

from __future__ import annotations

import numpy as np

from jaxiil.analysis.records import EpisodeRecords
from jaxiil.errors import InputError


def align(
    values: np.ndarray,
    encounter_step: np.ndarray,
    valid: np.ndarray,
    before: int,
    after: int,
) -> tuple[np.ndarray, np.ndarray]:
    """Cut a window around each episode's encounter.

    Args:
      values: (E, K, ...) per-step values.
      encounter_step: (E,) encounter index of each episode, each ≥ 0.
      valid: (E, K) prefix mask.
      before: steps before the encounter to keep (offsets -before .. -1).
      after: steps from the encounter on to keep (offsets 0 .. after - 1).

    Returns:
      aligned: (E, before + after, ...) float64, NaN where a step is outside the episode.
      offsets: (before + after,) int step offsets from the encounter.
    """
    if np.any(encounter_step < 0):
        raise InputError("align: every episode needs an encounter (encounter_step >= 0)")
    values = np.asarray(values, dtype=np.float64)
    e_count, k_count = valid.shape
    offsets = np.arange(-before, after)
    k = encounter_step[:, None] + offsets[None, :]  # (E, W)
    inside = (k >= 0) & (k < k_count)
    kc = np.clip(k, 0, k_count - 1)
    rows = np.arange(e_count)[:, None]
    ok = inside & valid[rows, kc]
    out = values[rows, kc]
    out[~ok] = np.nan
    return out, offsets


def imu_rotation_from_encounter(
    records: EpisodeRecords, before: int, after: int
) -> tuple[np.ndarray, np.ndarray]:
    """How far each IMU has turned from its orientation just before the encounter.

    The reference of an episode is its orientation at step enc - 1 (enc when the encounter is
    the first step); the angle of the relative rotation R_refᵀ R_k is arccos((tr - 1) / 2).

    Args:
      records: the episodes.
      before, after: window around the encounter, as in `align`.

    Returns:
      angles: (E_enc, before + after, 4) degrees, NaN outside episodes; IMUs base to tip.
      offsets: (before + after,) step offsets.
    """
    enc = records.encountered
    rot = records.obs[enc].reshape(int(enc.sum()), records.n_steps, 4, 3, 3).astype(np.float64)
    steps = records.encounter_step[enc]
    ref = rot[np.arange(steps.size), np.maximum(steps - 1, 0)]  # (E_enc, 4, 3, 3)
    trace = np.einsum("eiab,ekiab->eki", ref, rot)  # tr(ref^T R) = sum of elementwise products
    angles = np.degrees(np.arccos(np.clip((trace - 1.0) / 2.0, -1.0, 1.0)))
    return align(angles, steps, records.valid[enc], before, after)


def first_encounter_times(records: EpisodeRecords) -> np.ndarray:
    """(E_enc,) seconds from the episode start to the first contact, encountered episodes only."""
    return records.encounter_step[records.encountered].astype(np.float64) * records.dt


def encounter_locations(records: EpisodeRecords) -> np.ndarray:
    """(E_enc,) arc-length fraction (0 base, 1 tip) of the first contact."""
    return records.encounter_location[records.encountered].astype(np.float64)


def pre_post_steps(
    records: EpisodeRecords, window: int | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Masks of the pre- and post-encounter steps of encountered episodes.

    Args:
      records: the episodes.
      window: keep only the `window` steps before, and the `window` steps from, the encounter;
        None keeps all valid steps.

    Returns:
      pre, post: (E, K) bool masks; episodes without an encounter have no steps in either.
    """
    k = np.arange(records.n_steps)[None, :]
    enc = records.encounter_step[:, None]
    has = records.encountered[:, None]
    pre = has & records.valid & (k < enc)
    post = has & records.valid & (k >= enc)
    if window is not None:
        if window < 1:
            raise InputError(f"window must be at least 1 step, got {window}")
        pre &= k >= enc - window
        post &= k < enc + window
    return pre, post


def action_displacement(records: EpisodeRecords, window: int) -> np.ndarray:
    """Per-episode distance between the mean action just after and just before the encounter.

    d_e = ‖ mean(a_k, enc ≤ k < enc + w) − mean(a_k, enc − w ≤ k < enc) ‖₂ in the 4-d action
    space. Episodes whose encounter is at step 0 (no step before it) are left out.

    Args:
      records: the episodes.
      window: w, in control steps.

    Returns:
      (E',) displacements of the episodes with steps on both sides.
    """
    pre, post = pre_post_steps(records, window)
    n_pre = pre.sum(axis=1)
    n_post = post.sum(axis=1)
    keep = (n_pre > 0) & (n_post > 0)
    a = records.actions.astype(np.float64)
    mean_pre = np.einsum("ek,ekd->ed", pre, a)[keep] / n_pre[keep, None]
    mean_post = np.einsum("ek,ekd->ed", post, a)[keep] / n_post[keep, None]
    return np.linalg.norm(mean_post - mean_pre, axis=1)


def quartiles(x: np.ndarray) -> dict:
    """Median and inter-quartile range of `x` as a dict (NaN-free input)."""
    x = np.asarray(x, dtype=np.float64)
    if x.size == 0:
        return {"median": float("nan"), "q25": float("nan"), "q75": float("nan"), "n": 0}
    q25, med, q75 = np.percentile(x, [25, 50, 75])
    return {"median": float(med), "q25": float(q25), "q75": float(q75), "n": int(x.size)}


def arm_location_name(fraction: float) -> str:
    """A word for an arc-length fraction, as the paper names contact places ("tip", "mid-tip")."""
    if fraction >= 0.85:
        return "tip"
    if fraction >= 0.6:
        return "mid-tip"
    if fraction >= 0.35:
        return "middle"
    return "base side"
