"""The late decay of the learning rates (`sac.lr_decay`), as a factor on the optimiser's step.

The rates stay constant up to `lr_decay_start` env steps of the stage, then fall to
`lr_final_scale` times their value over `lr_decay_env_steps` and stay there: a
constant-then-anneal ("warmup-stable-decay") schedule, Hu et al. 2024, arXiv:2404.06395.
Why late and why at all: a blind actor's grid success swings several-fold between checkpoints
125 iterations apart at the constant rate (docs/results.md, session 21), the noise of the last
steps of a stochastic gradient method, which a falling step size averages out.

The factor multiplies Adam's update after the optimiser (the same as scaling its rate, since
Adam's update is linear in the rate), so the optimiser state keeps its structure: a run with a
decay resumes a run without one, and up to `lr_decay_start` both make the same updates (to the
rounding of two programs compiled apart). `jaxiil train --resume` therefore lets the decay keys
change while the run stands at or before the start: a run branched off at a checkpoint is the
run that had the decay from the beginning (docs/training.md, "A late learning-rate decay").
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp

from jaxiil.agents.anneal import anneal
from jaxiil.agents.config import SACConfig


def learning_rate_scale(sac: SACConfig, env_steps: jax.Array) -> jax.Array:
    """() float32: the factor on the actor's and the critics' learning rates.

    With progress s = clip((env_steps - start) / length, 0, 1) and final scale f:
    linear 1 - (1 - f) s; cosine f + (1 - f) (1 + cos(pi s)) / 2; none 1.

    Args:
        env_steps: () int, env steps collected so far in the stage (the warm-up's included).
    """
    if sac.lr_decay == "none":
        return jnp.ones((), jnp.float32)
    done = jnp.asarray(env_steps, jnp.float32) - sac.lr_decay_start
    s = jnp.clip(done / sac.lr_decay_env_steps, 0.0, 1.0)
    if sac.lr_decay not in ("linear", "cosine"):
        raise ValueError(f"unknown sac.lr_decay {sac.lr_decay!r}")
    return anneal(sac.lr_decay, 1.0, sac.lr_final_scale, s)


def scale_updates(sac: SACConfig, updates: Any, env_steps: jax.Array) -> Any:
    """The optimiser's `updates` times `learning_rate_scale`, unchanged (the same arrays,
    so the same program) without a decay."""
    if sac.lr_decay == "none":
        return updates
    scale = learning_rate_scale(sac, env_steps)
    return jax.tree.map(lambda u: (u * scale).astype(u.dtype), updates)
