"""Synthetic episode records with known answers — TEST DATA, NOT RESULTS.

Nothing here is simulated: arm shapes, forces, actions and latents are drawn from simple,
hand-written models so that every analysis has an answer known in advance (the planted wrapping
mode of each episode, the action shift at the encounter, the latent direction that separates
pre- from post-encounter steps, the outcome probability at each object position). The tests use
them to check that the analyses recover what was planted, and
`python -m jaxiil.analysis.synthetic --out demo.npz` writes a file for trying the `jaxiil eval`
and `jaxiil analyze` commands (its report says it is synthetic). Never report numbers computed
from these records as findings.

The model of one episode, in control steps k = 0 .. length - 1:
- the object sits at `object_xy`; the base starts at the workspace centre and follows an
  exploration path ("sweep", "raster" or "confined") until the encounter step, blending into the
  point right above the contact over the last few steps, and then stays;
- before the encounter the arm hangs straight down from the base; from the encounter on, the
  part beyond the contact's arc length curls around the object (radius 4 cm) by an angle that
  grows to about 1.6 π (a wrap) or rises and falls back (contact lost);
- the planted mode sets the curling direction, the contact's place along the arm and whether the
  arm kinks at the contact (a sharp bend and a force peak there);
- actions are Gaussian around one mean before the encounter and another after it (clipped to
  [-1, 1]); latents are Gaussian noise plus `latent_separation` along a fixed unit direction
  from the encounter on.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np

from jaxiil.analysis.coverage import coverage_curve
from jaxiil.analysis.records import EpisodeRecords
from jaxiil.errors import InputError

Probability = float | Callable[[np.ndarray], np.ndarray]

ARM_LENGTH = 0.30
OBJECT_RADIUS = 0.04
# planted modes: (direction +1 ccw / -1 cw, contact arc-length fraction, kinked)
MODES = (
    (+1, 0.65, False),
    (-1, 0.65, False),
    (+1, 0.35, False),
    (-1, 0.35, True),
    (+1, 0.55, True),
)
ACTION_MEAN_PRE = np.array([-0.5, -0.5, 0.3, 0.2])
# unit direction of the planted pre-to-post action shift (tendons pull, base slows)
ACTION_SHIFT_DIRECTION = np.array([1.0, 1.0, -0.5, -0.5]) / np.sqrt(2.5)


@dataclasses.dataclass(frozen=True)
class SyntheticTruth:
    """The answers planted in a synthetic record set.

    Attributes:
      modes: (E,) planted mode of each episode, -1 without an encounter.
      action_mean_pre, action_mean_post: (4,) means of the action noise model.
      latent_direction: (H,) unit direction added to latents from the encounter on.
    """

    modes: np.ndarray
    action_mean_pre: np.ndarray
    action_mean_post: np.ndarray
    latent_direction: np.ndarray


def exploration_path(
    kind: str, n: int, workspace: tuple[float, float, float, float], rng: np.random.Generator
) -> np.ndarray:
    """(n, 2) base path of a scripted explorer over `workspace`, starting at its centre.

    Args:
      kind: "sweep" (a Lissajous figure over most of the workspace), "raster" (back-and-forth
        lines over all of it, the predefined baseline) or "confined" (a small loop near the
        centre, like a policy that never learned to explore).
      n: steps.
      workspace: (x_min, x_max, y_min, y_max).
      rng: for the sweep's frequencies.
    """
    x0, x1, y0, y1 = workspace
    cx, cy, wx, wy = (x0 + x1) / 2, (y0 + y1) / 2, x1 - x0, y1 - y0
    t = np.arange(n) / max(n - 1, 1)
    if kind == "sweep":
        f1, f2 = rng.uniform(1.5, 2.5), rng.uniform(2.5, 3.5)
        return np.stack(
            [
                cx + 0.45 * wx * np.sin(2 * np.pi * f1 * t),
                cy + 0.45 * wy * np.sin(2 * np.pi * f2 * t),
            ],
            axis=1,
        )
    if kind == "raster":
        n_lines = 8
        u = t * n_lines
        line = np.minimum(np.floor(u), n_lines - 1)
        along = u - line
        along = np.where(line % 2 == 0, along, 1 - along)
        xs = x0 + 0.02 * wx + 0.96 * wx * along
        ys = y0 + 0.02 * wy + 0.96 * wy * (line + 0.5) / n_lines
        path = np.stack([xs, ys], axis=1)
        # go from the centre to the first line's start over the first steps
        lead = min(5, n)
        lam = np.linspace(0, 1, lead)[:, None]
        path[:lead] = (1 - lam) * np.array([cx, cy]) + lam * path[lead - 1]
        return path
    if kind == "confined":
        r = 0.08 * min(wx, wy)
        return np.stack(
            [cx + r * np.sin(2 * np.pi * 3 * t), cy + r * (1 - np.cos(2 * np.pi * 3 * t))], axis=1
        )
    raise InputError(f"exploration: unknown kind {kind!r} (sweep, raster, confined)")


def _probability(p: Probability, xy: np.ndarray) -> np.ndarray:
    out = np.broadcast_to(np.asarray(p(xy) if callable(p) else p, dtype=np.float64), (xy.shape[0],))
    if np.any((out < 0) | (out > 1)):
        raise InputError("synthetic: probabilities must lie in [0, 1]")
    return out


def _rotations_from_down(t: np.ndarray) -> np.ndarray:
    """(..., 3) unit tangents -> (..., 3, 3) rotations taking (0, 0, -1) onto them (Rodrigues)."""
    a = np.array([0.0, 0.0, -1.0])
    v = np.cross(a, t)
    c = t @ a
    vx = np.zeros(t.shape[:-1] + (3, 3))
    vx[..., 0, 1], vx[..., 0, 2], vx[..., 1, 2] = -v[..., 2], v[..., 1], -v[..., 0]
    vx[..., 1, 0], vx[..., 2, 0], vx[..., 2, 1] = v[..., 2], -v[..., 1], v[..., 0]
    # tangents never point straight up here, so 1 + c stays away from zero
    return np.eye(3) + vx + (vx @ vx) / (1.0 + c)[..., None, None]


def _arm_after_contact(
    s: np.ndarray,
    base: np.ndarray,
    obj: np.ndarray,
    phi0: float,
    theta: np.ndarray,
    direction: int,
    s_c: float,
    kinked: bool,
) -> np.ndarray:
    """(T, n_nodes, 3) arm shapes while curling around the object by angles theta (T,)."""
    n_t = theta.size
    out = np.zeros((n_t, s.size, 3))
    contact = np.array(
        [obj[0] + OBJECT_RADIUS * np.cos(phi0), obj[1] + OBJECT_RADIUS * np.sin(phi0)]
    )
    upper = s <= s_c
    frac = s[upper] / s_c
    out[:, upper, 0] = base[0] + frac * (contact[0] - base[0])
    out[:, upper, 1] = base[1] + frac * (contact[1] - base[1])
    out[:, upper, 2] = -s[upper]
    if kinked:
        # the node just above the contact pushed out radially: a sharp bend at the contact
        j = np.flatnonzero(upper)[-2]
        radial = np.array([np.cos(phi0), np.sin(phi0)])
        out[:, j, :2] += 0.035 * radial
    ell = s[~upper] - s_c  # arc length past the contact
    wrapped_len = OBJECT_RADIUS * theta[:, None]  # (T, 1)
    on = np.minimum(ell[None, :], wrapped_len)
    phi = phi0 + direction * on / OBJECT_RADIUS
    out[:, ~upper, 0] = obj[0] + OBJECT_RADIUS * np.cos(phi)
    out[:, ~upper, 1] = obj[1] + OBJECT_RADIUS * np.sin(phi)
    out[:, ~upper, 2] = -s_c - 0.08 * on
    free = np.maximum(ell[None, :] - wrapped_len, 0.0)
    tangent = direction * np.stack([-np.sin(phi), np.cos(phi)], axis=-1)
    # the free end hangs down at first and turns horizontal as the wrap develops
    alpha = np.clip(theta / (np.pi / 2), 0, 1)[:, None]
    vec = np.concatenate(
        [alpha[..., None] * tangent, -(1 - alpha)[..., None] * np.ones_like(free)[..., None]],
        axis=-1,
    )
    vec = vec / np.linalg.norm(vec, axis=-1, keepdims=True)
    out[:, ~upper, :] += free[..., None] * vec
    return out


def synthetic_records(
    *,
    grid: tuple[int, int] = (4, 4),
    per_cell: int = 4,
    n_steps: int = 80,
    n_elem: int = 10,
    latent_dim: int = 8,
    workspace: tuple[float, float, float, float] = (-0.25, 0.25, -0.25, 0.25),
    control_hz: float = 5.0,
    p_encounter: Probability = 0.95,
    p_wrap: Probability = 0.9,
    p_success: Probability = 0.95,
    n_modes: int = 5,
    mode_of: Callable[[np.ndarray, np.random.Generator], np.ndarray] | None = None,
    action_shift: float = 1.0,
    action_noise: float = 0.15,
    latent_separation: float = 3.0,
    encounter_range: tuple[float, float] = (0.2, 0.5),
    exploration: str = "sweep",
    ragged: bool = True,
    policy: str = "synthetic",
    object_name: str = "cylinder",
    checkpoint_step: int | None = None,
    seed: int = 0,
) -> tuple[EpisodeRecords, SyntheticTruth]:
    """A record set with planted answers (see the module docstring). Test data, not results.

    Objects sit at the centres of a `grid` of cells over `workspace`, `per_cell` episodes each,
    so E = nx * ny * per_cell.

    Args:
      grid: (nx, ny) object placement cells.
      per_cell: episodes per cell.
      n_steps: K.
      n_elem: arm elements.
      latent_dim: H (0 records no latent state).
      workspace: (x_min, x_max, y_min, y_max), metres.
      control_hz: control steps per second.
      p_encounter: probability of an encounter, a number or a function of object_xy (E, 2).
      p_wrap: probability of a wrap given an encounter, likewise.
      p_success: probability of a success given a wrap, likewise.
      n_modes: planted modes drawn uniformly (1 .. 5), unless `mode_of` is given.
      mode_of: (object_xy (E, 2), rng) -> (E,) planted mode, to tie modes to places.
      action_shift: distance between the pre- and post-encounter action means.
      action_noise: per-step action noise standard deviation.
      latent_separation: shift of the latents along their planted direction after the encounter.
      encounter_range: encounter step drawn uniformly in this range of fractions of K.
      exploration: base path before the encounter (see `exploration_path`).
      ragged: episodes end at random lengths in [0.85 K, K] (after the encounter window).
      policy, object_name, checkpoint_step: copied into meta.
      seed: everything random derives from it.

    Returns:
      The records and the `SyntheticTruth`.
    """
    if not 1 <= n_modes <= len(MODES):
        raise InputError(f"synthetic: n_modes must be in 1 .. {len(MODES)}, got {n_modes}")
    rng = np.random.default_rng(seed)
    nx, ny = grid
    x0, x1, y0, y1 = workspace
    cx = x0 + (np.arange(nx) + 0.5) * (x1 - x0) / nx
    cy = y0 + (np.arange(ny) + 0.5) * (y1 - y0) / ny
    gx, gy = np.meshgrid(cx, cy)
    object_xy = np.repeat(np.stack([gx.ravel(), gy.ravel()], axis=1), per_cell, axis=0)
    e_count, k_count = object_xy.shape[0], n_steps

    encountered = rng.random(e_count) < _probability(p_encounter, object_xy)
    wrapped = encountered & (rng.random(e_count) < _probability(p_wrap, object_xy))
    success = wrapped & (rng.random(e_count) < _probability(p_success, object_xy))
    modes = mode_of(object_xy, rng) if mode_of is not None else rng.integers(0, n_modes, e_count)
    modes = np.where(encountered, modes, -1)
    lo, hi = (int(round(f * k_count)) for f in encounter_range)
    enc_step = np.where(encountered, rng.integers(max(lo, 1), max(hi, lo + 1) + 1, e_count), -1)
    if ragged:
        lengths = rng.integers(int(0.85 * k_count), k_count + 1, e_count)
        lengths = np.maximum(lengths, enc_step + 2)
        lengths = np.minimum(lengths, k_count)
    else:
        lengths = np.full(e_count, k_count)

    n_nodes = n_elem + 1
    s = np.linspace(0.0, ARM_LENGTH, n_nodes)
    positions = np.zeros((e_count, k_count, n_nodes, 3))
    base_xy = np.zeros((e_count, k_count, 2))
    force = np.zeros((e_count, k_count, n_elem))
    wrap_angle = np.zeros((e_count, k_count))
    enc_loc = np.full(e_count, np.nan)
    for e in range(e_count):
        path = exploration_path(exploration, k_count, workspace, rng)
        if not encountered[e]:
            base_xy[e] = path
            positions[e, :, :, :2] = path[:, None, :]
            positions[e, :, :, 2] = -s
            continue
        direction, c_frac, kinked = MODES[int(modes[e])]
        # snap to the centre of the element holding the contact and jitter within a fifth of an
        # element, so that no contact sits on a node (where the shape would flip between two
        # discretisations and split a planted mode in two)
        centre = (np.floor(c_frac * n_elem) + 0.5) / n_elem
        c_frac = float(centre + rng.uniform(-0.2, 0.2) / n_elem)
        enc_loc[e] = c_frac
        s_c = c_frac * ARM_LENGTH
        phi0 = rng.uniform(0, 2 * np.pi)
        above = object_xy[e] + OBJECT_RADIUS * np.array([np.cos(phi0), np.sin(phi0)])
        k_e = int(enc_step[e])
        blend = min(5, k_e)
        base = path.copy()
        lam = np.clip((np.arange(k_count) - (k_e - blend)) / max(blend, 1), 0, 1)[:, None]
        base = (1 - lam) * base + lam * above
        base_xy[e] = base
        positions[e, :k_e, :, :2] = base[:k_e, None, :]
        positions[e, :k_e, :, 2] = -s
        t = np.arange(k_count - k_e, dtype=np.float64)
        tau = rng.uniform(3.0, 6.0)
        if wrapped[e]:
            theta = 1.6 * np.pi * (1 - np.exp(-t / tau))
        else:
            theta = 0.4 * np.pi * (t / tau) * np.exp(1 - t / tau)
        positions[e, k_e:] = _arm_after_contact(
            s, base[k_e], object_xy[e], phi0, theta, direction, s_c, kinked
        )
        wrap_angle[e, k_e:] = direction * theta
        # contact force on the elements lying on the object, growing with the wrap
        mid = 0.5 * (s[1:] + s[:-1]) - s_c
        on = (mid[None, :] >= -0.5 * ARM_LENGTH / n_elem) & (
            mid[None, :] <= OBJECT_RADIUS * np.maximum(theta[:, None], 0.05)
        )
        profile = 0.5 + theta[:, None] / (1.6 * np.pi)
        f = on * profile * rng.lognormal(0, 0.1, size=on.shape)
        if kinked:
            f[:, int(np.clip(np.searchsorted(s, s_c) - 1, 0, n_elem - 1))] *= 8.0
        force[e, k_e:] = f

    valid = np.arange(k_count)[None, :] < lengths[:, None]
    # position noise in proportion to the element length (2 mm at 10 elements), so the noise of
    # the bend and curl angles does not grow with the discretisation
    positions += rng.normal(0, 0.002 * 10 / n_elem, positions.shape)
    tip_xy = positions[:, :, -1, :2]
    k_idx = np.arange(k_count)[None, :]
    phase = (encountered[:, None] & (k_idx >= enc_step[:, None])).astype(np.int8)

    mean_post = ACTION_MEAN_PRE + action_shift * ACTION_SHIFT_DIRECTION
    means = np.where(phase[..., None] == 1, mean_post, ACTION_MEAN_PRE)
    actions = np.clip(means + rng.normal(0, action_noise, (e_count, k_count, 4)), -1, 1)

    direction_h = rng.normal(size=latent_dim)
    direction_h = (
        direction_h / max(np.linalg.norm(direction_h), 1e-12) if latent_dim else direction_h
    )
    latents = (
        rng.normal(size=(e_count, k_count, latent_dim))
        + latent_separation * phase[..., None] * direction_h
    )

    sensors = np.round(np.linspace(0.25, 1.0, 4) * n_elem).astype(int) - 1
    tangents = np.diff(positions, axis=2)[:, :, sensors]
    tangents /= np.linalg.norm(tangents, axis=-1, keepdims=True)
    obs = _rotations_from_down(tangents).reshape(e_count, k_count, 36)

    coverage = coverage_curve(tip_xy, valid, workspace, (10, 10))
    meta = {
        "policy": policy,
        "object": object_name,
        "checkpoint_step": checkpoint_step,
        "control_hz": float(control_hz),
        "workspace": [float(v) for v in workspace],
        "grid": [int(nx), int(ny)],
        "synthetic": True,
        "note": "synthetic test data (jaxiil.analysis.synthetic), not results",
    }
    records = EpisodeRecords(
        actions=actions,
        obs=obs,
        latents=latents,
        phase=phase,
        contact_force=force,
        positions=positions,
        tip_xy=tip_xy,
        base_xy=base_xy,
        wrap_angle=wrap_angle,
        coverage=coverage,
        valid=valid,
        object_xy=object_xy,
        encounter_step=enc_step,
        encounter_location=enc_loc,
        wrapped=wrapped,
        success=success,
        meta=meta,
    )
    truth = SyntheticTruth(
        modes=modes,
        action_mean_pre=ACTION_MEAN_PRE.copy(),
        action_mean_post=mean_post,
        latent_direction=direction_h,
    )
    return records, truth


def main(argv: list[str] | None = None) -> int:
    """Write a synthetic record file (test data) for trying the commands."""
    import argparse

    from jaxiil.analysis.records import save_records

    parser = argparse.ArgumentParser(
        prog="python -m jaxiil.analysis.synthetic",
        description="Write synthetic episode records (TEST DATA, not results) to try the "
        "`jaxiil eval` and `jaxiil analyze` commands.",
    )
    parser.add_argument("--out", required=True, metavar="FILE.npz", help="where to write")
    parser.add_argument("--grid", type=int, nargs=2, default=[6, 6], metavar=("NX", "NY"))
    parser.add_argument("--per-cell", type=int, default=4, help="episodes per placement cell")
    parser.add_argument("--steps", type=int, default=120, help="control steps per episode")
    parser.add_argument("--exploration", default="sweep", choices=("sweep", "raster", "confined"))
    parser.add_argument("--policy", default="synthetic")
    parser.add_argument("--checkpoint-step", type=int, default=None)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    try:
        records, _ = synthetic_records(
            grid=tuple(args.grid),
            per_cell=args.per_cell,
            n_steps=args.steps,
            exploration=args.exploration,
            policy=args.policy,
            checkpoint_step=args.checkpoint_step,
            seed=args.seed,
        )
        save_records(records, args.out)
    except InputError as err:
        print(f"synthetic: error: {err}")
        return 2
    print(f"wrote {records.n_episodes} synthetic episodes to {args.out} (test data, not results)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
