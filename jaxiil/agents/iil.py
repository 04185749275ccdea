"""IIL objective assignment (paper Eq. 1): which transitions train which actor objective.

Every transition with phase 1 (from the first contact on) goes to the grasp (SAC) objective.
Of the phase-0 transitions, a share `p(update)` goes to the reference-guided exploration
objective (Eq. 2) and the rest to the grasp objective; `p` falls over training from
`iil.start` to `iil.floor` in `iil.decay_updates` updates. Each transition is assigned
independently by a uniform draw `u < p`, so the expected share is exactly `p`.

In the exploration stage the reference does not exist yet: every valid transition is a SAC one.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from jaxiil.agents.anneal import anneal
from jaxiil.agents.config import IILConfig

DEFAULT_DECAY_UPDATES = 100_000


def exploration_share(
    cfg: IILConfig, update: jax.Array, env_steps: jax.Array | None = None
) -> jax.Array:
    """p: the share of phase-0 transitions assigned to the exploration objective.

    linear: start + (floor - start) * s; cosine: floor + (start - floor) (1 + cos(pi s)) / 2;
    constant: start; with progress s = min(update / decay_updates, 1), or
    s = min(env_steps / decay_env_steps, 1) where the config counts the decay in env steps.

    Args:
        update: () int, gradient updates made so far in the stage.
        env_steps: () int, env steps collected so far in the stage (all envs, the warm-up's
            included); needed only where `cfg.decay_env_steps` is set.
    """
    if cfg.decay_env_steps is not None:
        if env_steps is None:
            raise ValueError("iil.decay_env_steps is set: exploration_share needs env_steps")
        done, length = env_steps, cfg.decay_env_steps
    else:
        done = update
        length = DEFAULT_DECAY_UPDATES if cfg.decay_updates is None else cfg.decay_updates
    s = jnp.clip(jnp.asarray(done, jnp.float32) / length, 0.0, 1.0)
    if cfg.schedule == "constant":
        return jnp.asarray(cfg.start, jnp.float32)
    if cfg.schedule not in ("linear", "cosine"):
        raise ValueError(f"unknown schedule {cfg.schedule!r}")
    return anneal(cfg.schedule, cfg.start, cfg.floor, s)


def grasp_weight(cfg: IILConfig, env_steps: jax.Array | None = None) -> jax.Array:
    """() float32: lambda_grasp of Eq. 1 at this point of the stage (beyond the paper: a late
    fall of it, `iil.grasp_decay`).

    `grasp_weight` up to `grasp_decay_start` env steps, then, with progress
    s = clip((env_steps - start) / grasp_decay_env_steps, 0, 1), the linear or cosine move
    (jaxiil.agents.anneal) to `grasp_final_weight`; `grasp_weight` throughout without a decay.
    Why: trained long, the blind actor lifts most at 3,000-4,500 iterations and then unlearns
    the lift while its return climbs (docs/results.md, session 26); the imitation terms alone
    past a point test whether the SAC term's pull towards the shaped reward is what undoes it.

    Args:
        env_steps: () int, env steps collected so far in the stage; needed with a decay.
    """
    if cfg.grasp_decay == "none":
        return jnp.asarray(cfg.grasp_weight, jnp.float32)
    if cfg.grasp_decay not in ("linear", "cosine"):
        raise ValueError(f"unknown iil.grasp_decay {cfg.grasp_decay!r}")
    if env_steps is None:
        raise ValueError("iil.grasp_decay is set: grasp_weight needs env_steps")
    done = jnp.asarray(env_steps, jnp.float32) - cfg.grasp_decay_start
    s = jnp.clip(done / cfg.grasp_decay_env_steps, 0.0, 1.0)
    return anneal(cfg.grasp_decay, cfg.grasp_weight, cfg.grasp_final_weight, s)


def temperature_scale(cfg: IILConfig, env_steps: jax.Array | None = None) -> jax.Array:
    """() float32: the factor on the iil stage's temperature update, the grasp weight in force
    over the configured one, at most 1 (1 without a fall; where the configured weight is 0,
    1 while the weight in force is above 0 and 0 while it is 0).

    The temperature tunes the spread of the policy that Eq. 3 trains; where that term weighs
    less, the actor answers the temperature less, and with a weight of 0 not at all. Left at
    full rate, alpha then climbs without bound while the entropy stays below its target, and
    the critics' soft targets (r - alpha log pi) with it: in the first faded runs alpha reached
    6e18 and the critic loss inf (docs/results.md, session 27). The factor slows the
    temperature with the term and stops it where the term is gone.
    """
    w = grasp_weight(cfg, env_steps)
    if cfg.grasp_weight == 0:
        return (w > 0).astype(jnp.float32)
    return jnp.minimum(w / cfg.grasp_weight, 1.0)


def assign(
    key: jax.Array, phase: jax.Array, valid: jax.Array, share: jax.Array, iil_stage: bool
) -> tuple[jax.Array, jax.Array]:
    """The two binary masks m_exp, m_grasp of Eq. 1 (float, same shape as `phase`).

    Args:
        key: PRNG key for the per-transition draw.
        phase: (...) int, 0 before the first contact, 1 after.
        valid: (...) float, 1 for transitions that are trained on at all (0: padding, burn-in).
        share: () the exploration share p of phase-0 transitions.
        iil_stage: False in the exploration stage (no reference yet: everything to SAC).

    Returns:
        m_exp, m_grasp: disjoint masks with m_exp + m_grasp = valid.
    """
    valid = valid.astype(jnp.float32)
    if not iil_stage:
        return jnp.zeros_like(valid), valid
    u = jax.random.uniform(key, phase.shape)
    to_exp = (phase == 0) & (u < share)
    m_exp = valid * to_exp.astype(jnp.float32)
    return m_exp, valid - m_exp
