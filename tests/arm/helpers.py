"""Helpers shared by the arm tests."""

from __future__ import annotations

import jax
import jax.numpy as jnp


def batch_params(params, n):
    """A batch of n copies of params (leading axis), for vmapped steps."""
    return jax.tree.map(lambda a: jnp.broadcast_to(a, (n,) + jnp.shape(a)), params)


def with_object(params, radius=None, height=None, mass=None, friction=None, at=None):
    """Params with fixed object properties and, optionally, its position pinned at `at`."""
    ranges = params.ranges
    for name, value in (
        ("object_radius", radius),
        ("object_height", height),
        ("object_mass", mass),
        ("object_friction", friction),
    ):
        if value is not None:
            ranges = ranges.replace(**{name: jnp.asarray([value, value], jnp.float32)})
    params = params.replace(ranges=ranges)
    if at is not None:
        lo = jnp.asarray(at, jnp.float32)
        params = params.replace(
            region_lo=lo, region_hi=lo + 1e-6, clearance=jnp.asarray(-1.0, jnp.float32)
        )
    return params
