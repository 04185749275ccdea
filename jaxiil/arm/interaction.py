"""Privileged measures of the arm-object interaction: contact per element and the wrap angle.

Never part of the observation; they feed the rewards, the phase and the analyses.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from jaxiil.rod import contact as rod_contact
from jaxiil.rod import math as rm
from jaxiil.rod.types import ContactParams, Cylinders, RodParams, RodState


def object_contact_forces(
    params: RodParams, state: RodState, cylinders: Cylinders, contact: ContactParams, dt
) -> jax.Array:
    """Contact force of the object on each element (ground excluded), (3, n), N."""
    return rod_contact.cylinder_contact(params, state, cylinders, contact, dt).element_forces


def wrap_angle(x: jax.Array, centre: jax.Array, axis: jax.Array, reach, half_extent) -> jax.Array:
    """Angle the arm turns around the object's axis while close to it, () radians (signed).

    The nodes are expressed in cylindrical coordinates about the axis through `centre`; the
    turn of each pair of consecutive nodes that are both within `reach` of the axis and within
    `half_extent` of the centre along it is summed. A full loop around the object gives 2 pi,
    its sign the direction (positive: counter-clockwise seen from the axis' tip).

    Args:
      x: node positions, (3, n+1).
      centre: (3,); axis: unit (3,).
      reach: radial distance counting as close (object radius + arm radius + margin).
      half_extent: axial half extent counting as close.
    """
    rel = x - centre[:, None]
    z = axis @ rel
    radial = rel - axis[:, None] * z
    helper = jnp.where(
        jnp.abs(axis[2]) < 0.9, jnp.array([0.0, 0.0, 1.0]), jnp.array([1.0, 0.0, 0.0])
    )
    e1 = jnp.cross(axis, helper)
    e1 = e1 / jnp.linalg.norm(e1)
    e2 = jnp.cross(axis, e1)
    phi = jnp.arctan2(e2 @ radial, e1 @ radial)
    close = (rm.norm(radial) < reach) & (jnp.abs(z) < half_extent)
    turn = jnp.mod(phi[1:] - phi[:-1] + jnp.pi, 2.0 * jnp.pi) - jnp.pi  # wrapped to [-pi, pi)
    return jnp.sum(jnp.where(close[1:] & close[:-1], turn, 0.0))


def first_contact_location(force_norm: jax.Array) -> jax.Array:
    """Arc-length fraction (element centre) of the element bearing the largest force, ()."""
    n = force_norm.shape[0]
    return (jnp.argmax(force_norm).astype(jnp.float32) + 0.5) / n
