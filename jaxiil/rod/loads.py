"""External loads on the rod: gravity and user loads (point, distributed, torques, couples).

Each function returns (forces on the nodes (3, n+1, *B) world frame, torques on the elements
(3, n, *B) material frame), the convention `jaxiil.rod.step` sums.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from jaxiil.rod import math as rm
from jaxiil.rod.types import Loads, RodParams, RodState


def gravity(params: RodParams) -> jax.Array:
    """Weight of the lumped node masses, (3, n+1, *B), N."""
    return params.node_mass * params.gravity[:, None]


def external(state: RodState, loads: Loads) -> tuple[jax.Array, jax.Array]:
    """Forces on the nodes and material-frame torques on the elements from `loads`.

    A distributed force integrated over an element is shared equally by its two nodes;
    world-frame torques are turned into the material frame with the element's directors.
    """
    forces = jnp.zeros_like(state.x)
    torques = jnp.zeros_like(state.omega)
    if loads.node_forces is not None:
        forces = forces + loads.node_forces
    if loads.element_forces is not None:
        half = 0.5 * loads.element_forces
        pad = jnp.zeros_like(half[:, :1])
        forces = forces + jnp.concatenate([half, pad], 1) + jnp.concatenate([pad, half], 1)
    if loads.element_torques is not None:
        torques = torques + rm.matvec(state.Q, loads.element_torques)
    if loads.element_couples is not None:
        torques = torques + loads.element_couples
    return forces, torques


def tip_loads(state: RodState, force=None, torque=None) -> Loads:
    """Loads with a world-frame force on the last node and a world-frame torque on the last
    element, for a single rod or a batch ((3,) or (3, *B) values)."""
    node_forces = element_torques = None
    if force is not None:
        f = jnp.asarray(force, state.x.dtype)
        node_forces = jnp.zeros_like(state.x).at[:, -1].set(f)
    if torque is not None:
        m = jnp.asarray(torque, state.x.dtype)
        element_torques = jnp.zeros_like(state.omega).at[:, -1].set(m)
    return Loads(node_forces=node_forces, element_torques=element_torques)
