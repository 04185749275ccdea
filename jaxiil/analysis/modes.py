"""Wrapping modes: K-means on post-encounter interaction dynamics.

The features describe only how the arm and the contact evolve after the first encounter —
whole-arm geometry and contact force along the arm — and none of the task variables (grasp
progress `wrap_angle`, `wrapped`, `success`, the object's position). So a mode is found from the
physics of the interaction alone, and its success rate is an outcome, not an input.

Features of one episode, at `n_times` instants evenly spread over the `window` steps from the
encounter on (an episode that ended sooner holds its last state):
- geometry, intrinsic to the arm's shape so a mode does not split by where in the workspace or
  from which heading it happened: for each element its inclination from hanging straight down,
  and for each pair of neighbouring elements the bend angle between them and the vertical
  component of their cross product (its sign tells clockwise from counter-clockwise curling
  seen from above);
- contact: log(1 + f / f₀) of each element's contact force, with f₀ the median positive force of
  the whole set (log, because a kink concentrates forces an order of magnitude above the rest).

Columns are centred and each feature family is scaled to a fixed share of the total variance —
inclination, bend and curl a sixth each, contact force a half — so geometry and contact weigh
the same whatever the element count, and the curl (the only family that tells clockwise from
counter-clockwise) is not drowned by the larger inclination and bend differences of the contact
place. Columns are deliberately *not* standardised one by one: that would blow the noise-level
wiggle of the straight upper arm up to the weight of the curl of the wrapped part. PCA then keeps
the leading components and K-means (`sklearn`) clusters them, for each k in a range; the number
of modes is the k with the highest silhouette score.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from sklearn.cluster import KMeans
from sklearn.decomposition import PCA
from sklearn.metrics import silhouette_score

from jaxiil.analysis.records import EpisodeRecords
from jaxiil.errors import InputError


def _shape_descriptors(positions: np.ndarray) -> np.ndarray:
    """(..., n_nodes, 3) node positions -> (..., 3 n_elem - 2) intrinsic shape descriptors."""
    t = np.diff(positions, axis=-2)
    t = t / np.maximum(np.linalg.norm(t, axis=-1, keepdims=True), 1e-12)
    inclination = np.arccos(np.clip(-t[..., 2], -1.0, 1.0))
    dot = np.sum(t[..., :-1, :] * t[..., 1:, :], axis=-1)
    bend = np.arccos(np.clip(dot, -1.0, 1.0))
    curl = t[..., :-1, 0] * t[..., 1:, 1] - t[..., :-1, 1] * t[..., 1:, 0]
    return np.concatenate([inclination, bend, curl], axis=-1)


def sample_steps(
    records: EpisodeRecords, window: int, n_times: int
) -> tuple[np.ndarray, np.ndarray]:
    """Steps at which an encountered episode is described.

    Returns:
      episodes: (E_enc,) indices of the encountered episodes.
      steps: (E_enc, n_times) step indices, enc + round(linspace(0, window - 1)), held at the
        last valid step.
    """
    if window < 1 or n_times < 1:
        raise InputError(f"modes: window and n_times must be positive, got {window}, {n_times}")
    episodes = np.flatnonzero(records.encountered)
    offsets = np.round(np.linspace(0, window - 1, n_times)).astype(np.int64)
    steps = records.encounter_step[episodes, None] + offsets[None, :]
    steps = np.minimum(steps, records.lengths[episodes, None] - 1)
    return episodes, steps


def mode_features(
    records: EpisodeRecords, *, window: int, n_times: int = 6
) -> tuple[np.ndarray, np.ndarray]:
    """Post-encounter interaction features of the encountered episodes.

    Args:
      records: the episodes.
      window: post-encounter steps described.
      n_times: instants sampled in the window.

    Returns:
      features: (E_enc, n_times * (4 n_elem - 2)) raw features (geometry block then contact).
      episodes: (E_enc,) episode indices of the rows.
    """
    episodes, steps = sample_steps(records, window, n_times)
    if episodes.size == 0:
        raise InputError("modes: no episode has an encounter")
    rows = episodes[:, None]
    geometry = _shape_descriptors(records.positions[rows, steps].astype(np.float64))
    force = records.contact_force[rows, steps].astype(np.float64)
    positive = records.contact_force[records.valid]
    positive = positive[positive > 0]
    f0 = float(np.median(positive)) if positive.size else 1.0
    contact = np.log1p(force / f0)
    n = episodes.size
    return np.concatenate([geometry.reshape(n, -1), contact.reshape(n, -1)], axis=1), episodes


# feature families and the share of the total variance each is given: the three shape
# descriptors share the geometry half, contact force has the other half
FAMILIES = ("inclination", "bend", "curl", "contact")
FAMILY_SHARE = (1 / 6, 1 / 6, 1 / 6, 1 / 2)


def feature_families(n_elem: int, n_times: int) -> np.ndarray:
    """(F,) family index (into `FAMILIES`) of each column of `mode_features`."""
    per_time = np.concatenate(
        [np.zeros(n_elem), np.ones(n_elem - 1), np.full(n_elem - 1, 2)]
    ).astype(np.int64)
    return np.concatenate([np.tile(per_time, n_times), np.full(n_times * n_elem, 3)])


def embed(
    features: np.ndarray, families: np.ndarray, n_components: int = 10, seed: int = 0
) -> np.ndarray:
    """Centre, give each feature family its share of the variance, reduce with PCA.

    Args:
      features: (N, F) raw features.
      families: (F,) family index of each column (see `feature_families`).
      n_components: PCA components kept (at most N and F).
      seed: PCA seed (only used by its randomised solvers).

    Returns:
      (N, n_components') embedding.
    """
    z = features - features.mean(axis=0)
    for f, share in enumerate(FAMILY_SHARE):
        cols = families == f
        total = float(np.sum(z[:, cols].var(axis=0)))
        # a family without variance (e.g. no contact force recorded) carries no information
        if total > 0:
            z[:, cols] *= np.sqrt(share / total)
    k = int(min(n_components, z.shape[0], z.shape[1]))
    return PCA(n_components=k, random_state=seed).fit_transform(z)


def choose_k(
    z: np.ndarray, k_range: tuple[int, int] = (2, 8), seed: int = 0
) -> tuple[int, dict[int, float], dict[int, np.ndarray]]:
    """K-means for each k in `k_range` (inclusive) and the k of highest silhouette score.

    Returns:
      best_k, silhouette score per k, labels per k.
    """
    k_lo, k_hi = int(k_range[0]), min(int(k_range[1]), z.shape[0] - 1)
    if k_lo < 2 or k_hi < k_lo:
        raise InputError(
            f"modes: need 2 <= k_min <= k_max < number of episodes ({z.shape[0]}), got {k_range}"
        )
    scores, labels = {}, {}
    for k in range(k_lo, k_hi + 1):
        lab = KMeans(n_clusters=k, n_init=10, random_state=seed).fit_predict(z)
        labels[k] = lab
        scores[k] = float(silhouette_score(z, lab)) if np.unique(lab).size > 1 else -1.0
    best = max(scores, key=lambda k: (scores[k], -k))
    return best, scores, labels


@dataclasses.dataclass(frozen=True)
class ModeResult:
    """Wrapping modes of a record set, numbered 0.. by decreasing size.

    Attributes:
      k: number of modes.
      silhouette: silhouette score per k tried.
      episodes: (N,) episode index of each clustered episode.
      labels: (N,) mode of each.
      representative: (k,) episode index of the member closest to each mode's centre.
      success_rate, count: (k,) per mode.
      direction: (k,) "ccw", "cw" or "mixed": majority sign of the final wrap angle (for the
        description only; the clustering never saw it).
      encounter_location: (k,) median arc-length fraction of the first contact.
    """

    k: int
    silhouette: dict[int, float]
    episodes: np.ndarray
    labels: np.ndarray
    representative: np.ndarray
    success_rate: np.ndarray
    count: np.ndarray
    direction: list[str]
    encounter_location: np.ndarray


def wrapping_modes(
    records: EpisodeRecords,
    *,
    window: int,
    n_times: int = 6,
    k_range: tuple[int, int] = (2, 8),
    n_components: int = 10,
    seed: int = 0,
) -> ModeResult:
    """Cluster the encountered episodes of `records` into wrapping modes (see the module doc)."""
    features, episodes = mode_features(records, window=window, n_times=n_times)
    z = embed(features, feature_families(records.n_elem, n_times), n_components, seed)
    k, scores, labels_by_k = choose_k(z, k_range, seed)
    raw = labels_by_k[k]
    order = np.argsort(-np.bincount(raw, minlength=k), kind="stable")
    relabel = np.empty(k, dtype=np.int64)
    relabel[order] = np.arange(k)
    labels = relabel[raw]
    rep, sr, count, direction, loc = [], [], [], [], []
    for m in range(k):
        members = np.flatnonzero(labels == m)
        centre = z[members].mean(axis=0)
        rep.append(episodes[members[np.argmin(np.linalg.norm(z[members] - centre, axis=1))]])
        ep = episodes[members]
        sr.append(float(records.success[ep].mean()))
        count.append(members.size)
        final = records.wrap_angle[ep, records.lengths[ep] - 1]
        share_ccw = float(np.mean(final > 0))
        direction.append("ccw" if share_ccw >= 0.75 else "cw" if share_ccw <= 0.25 else "mixed")
        loc.append(float(np.median(records.encounter_location[ep])))
    return ModeResult(
        k=k,
        silhouette=scores,
        episodes=episodes,
        labels=labels,
        representative=np.array(rep),
        success_rate=np.array(sr),
        count=np.array(count),
        direction=direction,
        encounter_location=np.array(loc),
    )
