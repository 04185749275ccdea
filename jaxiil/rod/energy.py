"""Energies of the rod, for conservation checks and diagnostics."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from jaxiil.rod import math as rm
from jaxiil.rod.boundary import clamp_energy
from jaxiil.rod.elastic import elastic_energy
from jaxiil.rod.geometry import geometry
from jaxiil.rod.types import BasePose, RodParams, RodState


def kinetic_energy(params: RodParams, state: RodState) -> jax.Array:
    """1/2 sum m |v|^2 + 1/2 sum w . (J / e) w, (*B), joules."""
    e = geometry(params, state.x).dilatation
    translational = 0.5 * jnp.sum(params.node_mass * rm.dot(state.v, state.v), axis=0)
    rotational = 0.5 * jnp.sum(rm.dot(state.omega, params.inertia * state.omega) / e, axis=0)
    return translational + rotational


def gravitational_energy(params: RodParams, state: RodState) -> jax.Array:
    """-sum m g . x, (*B), joules."""
    return -jnp.sum(params.node_mass * rm.dot(params.gravity[:, None], state.x), axis=0)


def total_energy(params: RodParams, state: RodState, base: BasePose | None = None) -> jax.Array:
    """Kinetic + strain + gravitational energy, (*B), joules.

    With `base`, the strain energy of the half element between the clamp and element 0's
    centre (`boundary.clamp_couple`) is included.
    """
    energy = (
        kinetic_energy(params, state)
        + elastic_energy(params, state, geometry(params, state.x))
        + gravitational_energy(params, state)
    )
    if base is not None:
        energy = energy + clamp_energy(params, state, base)
    return energy
