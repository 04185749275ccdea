"""An exponential moving average of the actor's weights, kept through training.

Why: on the CPU touch-graze runs neighbouring checkpoints 125 iterations apart lift from 1 to 24
of the same 143 grid episodes, and the mean of the weights of six checkpoints lifts about twice
as often as those checkpoints do alone (docs/results.md, sessions 21 and 29; stochastic weight
averaging, Izmailov et al. 2018, arXiv:1803.05407). That mean needs the checkpoints kept and
exists only every `checkpoint_every` iterations. An exponential moving average of the iterates
(Polyak & Juditsky 1992) is the same idea carried along at every iteration, at the cost of one
more copy of the actor in the train state.

With decay d per gradient update and U updates in an iteration, the average after it is

    average <- d**U * average + (1 - d**U) * actor,

the average of the actor over about the last 1 / (1 - d) updates (its weights' mean age). It is
updated once per iteration, on the actor the iteration's last update left, so U = 0 (warm-up)
leaves it unchanged. It is read by evaluation and export only: training never sees it.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp


def init(actor_params: Any) -> Any:
    """The average at the start: a copy of the actor (leaves of the actor's shapes and dtypes)."""
    return jax.tree.map(jnp.copy, actor_params)


def update(average: Any, actor_params: Any, decay: float, n_updates: jax.Array) -> Any:
    """The average after an iteration of `n_updates` gradient updates that left `actor_params`.

    Args:
      average, actor_params: pytrees of the same structure (float leaves).
      decay: the per-update decay d, in [0, 1).
      n_updates: () int, the updates of the iteration (0: the average is unchanged).
    """
    keep = jnp.power(jnp.float32(decay), jnp.asarray(n_updates, jnp.float32))
    return jax.tree.map(
        lambda a, p: (keep * a + (1.0 - keep) * p).astype(a.dtype), average, actor_params
    )


def horizon(decay: float) -> float:
    """The mean age of the averaged weights, in updates: 1 / (1 - d) (inf for d = 1)."""
    return float("inf") if decay >= 1.0 else 1.0 / (1.0 - decay)
