"""`jaxiil gap simulate`: trial logs from the reality model (random smooth actions).

Each trial is one `.npz` trial log (`jaxiil.triallog`, DESIGN.md) with `meta.source =
"reality-model"`, `meta.effects` (magnitudes, seed, options), `meta.object_xy` / `object_yaw`,
`meta.config` (the arm config, so a replay rebuilds the same initial state), the seed and the
trial's index; `imu_t` / `imu_raw` hold what the (misaligned, biased, noisy) chips read.
"""

from __future__ import annotations

from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from jaxiil.arm import config as arm_config
from jaxiil.arm.env import BlindGraspEnv
from jaxiil.errors import InputError
from jaxiil.reality import model
from jaxiil.reality import trials as trial_setup
from jaxiil.reality.effect_params import resolve
from jaxiil.reality.effects import EffectSet
from jaxiil.triallog import write_trial


def simulate_arrays(effects: EffectSet, design: dict, cfg, chunk: int = 6) -> list[dict]:
    """Run the reality model open loop on a trial design; one dict of log arrays per trial."""
    env = model.RealityEnv(BlindGraspEnv(cfg), effects)
    fx = resolve(env.effects)
    n, k = design["actions"].shape[:2]
    s = cfg.task.samples_per_step
    out_all = []
    for start in range(0, n, chunk):
        idx = list(range(start, min(start + chunk, n)))
        pad = idx + [idx[-1]] * (chunk - len(idx))
        place = model.Placement(
            xy=jnp.asarray(design["object_xy"][pad]), yaw=jnp.asarray(design["object_yaw"][pad])
        )
        out = model.batched_rollout(
            env,
            model.stack_effects([fx] * chunk),
            jnp.asarray(design["actions"][pad]),
            place,
            jnp.stack([jax.random.PRNGKey(0)] * chunk),
        )
        out = {key: np.asarray(v) for key, v in out.items()}
        for b, i in enumerate(idx):
            dt = cfg.task.control_dt
            out_all.append(
                {
                    "t": np.arange(k) * dt,
                    "actions": design["actions"][i],
                    "obs": out["obs"][b],
                    "base_position": out["base_target"][b],
                    "imu_t": (np.arange(k * s) + 1.0) * dt / s,
                    "imu_raw": out["imu_raw"][b].reshape(k * s, 4, 6),
                    "contact_steps": int(out["contact"][b].sum()),
                    "blowup": bool(out["blowup"][b].any()),
                }
            )
    return out_all


def write_logs(
    out_dir: str | Path,
    effects: EffectSet,
    n_trials: int,
    seed: int,
    cfg=None,
    design: dict | None = None,
) -> list[Path]:
    """Simulate N trials and write their logs `trial_000.npz`, ... into out_dir.

    Returns:
      the paths written.

    Raises:
      InputError: a bad count, or out_dir holds trial logs already.
    """
    if n_trials < 1:
        raise InputError(f"--trials: need at least 1 trial, got {n_trials}")
    cfg = cfg or trial_setup.trial_config()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    if any(out_dir.glob("*.npz")):
        raise InputError(f"--out: {out_dir} already holds trial logs; choose an empty folder")
    design = design or trial_setup.design(n_trials, seed, cfg)
    arrays = simulate_arrays(effects, design, cfg)
    paths = []
    cfg_dict = arm_config.to_dict(cfg)
    for i, a in enumerate(arrays):
        meta = {
            "source": "reality-model",
            "effects": effects.to_meta(),
            "object_xy": [float(v) for v in design["object_xy"][i]],
            "object_yaw": float(design["object_yaw"][i]),
            "object": cfg.object.shape,
            "config": cfg_dict,
            "seed": int(seed),
            "trial": i,
            "success": None,
            "contact_steps": a.pop("contact_steps"),
            "blowup": a.pop("blowup"),
        }
        paths.append(write_trial(out_dir / f"trial_{i:03d}.npz", meta=meta, **a))
    return paths
