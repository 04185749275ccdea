"""The trial setup of the reality model and the diagnosis: a small arm, smooth random actions.

Sized so that the diagnosis and the self-check run on two CPU cores: a 10-element arm, 2e-4 s
substeps, 5 Hz control with 8 IMU samples a step (40 Hz, the robot's "about 38 Hz"), 6 s
trials. The actions are designed to separate the effects (docs/reality.md): each trial starts
at rest (pre-curvature and misalignment show as static offsets), then holds and ramps of the
tendons between random levels (static vs moving; the reversals expose backlash and latency),
base moves with stops (base lag, the IMUs' inertia), and the object is placed where the
moving arm sometimes reaches it (contact).
"""

from __future__ import annotations

import numpy as np

from jaxiil.arm import config as arm_config
from jaxiil.errors import InputError

TRIAL_SECONDS = 6.0

DEFAULT_CONFIG: dict = {
    "arm": {"n_elem": 10},
    "task": {
        "dt": 2.0e-4,
        "control_hz": 5.0,
        "samples_per_step": 8,
        "task_time": TRIAL_SECONDS,
        "settle_time": 1.0,
    },
    "sensors": {"raw": True},
    "object": {"region_x": [-0.12, 0.12], "region_y": [-0.12, 0.12]},
}


def trial_config(overrides: dict | None = None, seconds: float = TRIAL_SECONDS):
    """The ArmEnvConfig of the trials (DEFAULT_CONFIG merged with overrides)."""
    d = arm_config.merge(DEFAULT_CONFIG, overrides or {})
    d = arm_config.merge(d, {"task": {**d.get("task", {}), "task_time": float(seconds)}})
    d = arm_config.merge(d, {"sensors": {**d.get("sensors", {}), "raw": True}})
    return arm_config.from_dict(d)


def n_steps(cfg) -> int:
    """Control steps of a trial (the task time; the lift never starts inside a trial)."""
    return cfg.task.task_steps


def smooth_actions(rng: np.random.Generator, k: int) -> np.ndarray:
    """Random smooth actions: piecewise-linear between knots 2 to 6 steps apart, (k, 4).

    Tendons: released (-1) with probability 0.3 at a knot, else a level in [-1, 1]; a knot
    repeats the previous level with probability 0.3 (a hold). Base: 0 (still) with probability
    0.4, else a velocity command in [-1, 1]. The first two steps are at rest.
    """
    knots = [0, 2]
    while knots[-1] < k:
        knots.append(knots[-1] + int(rng.integers(2, 7)))
    values = np.zeros((len(knots), 4))
    values[:2, :2] = -1.0
    for i in range(2, len(knots)):
        for c in range(2):
            if rng.random() < 0.3:
                values[i, c] = values[i - 1, c]
            elif rng.random() < 0.3:
                values[i, c] = -1.0
            else:
                values[i, c] = rng.uniform(-1.0, 1.0)
        for c in (2, 3):
            values[i, c] = 0.0 if rng.random() < 0.4 else rng.uniform(-1.0, 1.0)
    steps = np.arange(k)
    out = np.stack([np.interp(steps, knots, values[:, c]) for c in range(4)], axis=1)
    return np.clip(out, -1.0, 1.0).astype(np.float32)


def placement(rng: np.random.Generator, cfg) -> tuple[np.ndarray, float]:
    """An object position (2,) m clear of the hanging arm, and a yaw (rad)."""
    o = cfg.object
    radius = arm_config._as_range(o.radius)[1]
    need = radius + cfg.arm.radius + o.clearance
    start = np.asarray(cfg.base.start, float)
    if o.shape != "cylinder":
        need = max(need, 2 * radius + cfg.arm.radius + o.clearance)
    for _ in range(100):
        xy = np.array([rng.uniform(*o.region_x), rng.uniform(*o.region_y)])
        if np.linalg.norm(xy - start) >= need:
            return xy, float(rng.uniform(0.0, 2.0 * np.pi))
    raise InputError("object.region: no placement clear of the hanging arm")


def design(n: int, seed: int, cfg) -> dict:
    """N trials' actions and object placements from a seed.

    Returns:
      dict: actions (N, K, 4) float32, object_xy (N, 2), object_yaw (N,).
    """
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x7472]))
    k = n_steps(cfg)
    acts, xys, yaws = [], [], []
    for _ in range(n):
        acts.append(smooth_actions(rng, k))
        xy, yaw = placement(rng, cfg)
        xys.append(xy)
        yaws.append(yaw)
    return {
        "actions": np.stack(acts),
        "object_xy": np.stack(xys).astype(np.float32),
        "object_yaw": np.asarray(yaws, np.float32),
    }
