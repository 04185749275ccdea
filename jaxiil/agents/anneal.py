"""The shapes of the schedules that move a value from one level to another over training.

Shared by the IIL exploration share (`iil.schedule`, jaxiil.agents.iil) and the late
learning-rate decay (`sac.lr_decay`, jaxiil.agents.lr_schedule), so that "linear" and "cosine"
mean the same curve in both.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def anneal(shape: str, start: float, end: float, progress: jax.Array) -> jax.Array:
    """The value at `progress` s in [0, 1] of a move from `start` (s = 0) to `end` (s = 1).

    linear: start + (end - start) s; cosine: end + (start - end) (1 + cos(pi s)) / 2, the
    half-cosine of Loshchilov & Hutter 2017 (arXiv:1608.03983), flat at both ends.

    Raises:
        ValueError: another shape.
    """
    if shape == "linear":
        return start + (end - start) * progress
    if shape == "cosine":
        return end + (start - end) * 0.5 * (1.0 + jnp.cos(jnp.pi * progress))
    raise ValueError(f"unknown schedule shape {shape!r}")
