"""Internal forces and couples of the rod: elastic stresses and the rigid-body terms.

Gazzola et al. 2018, eqs. 2.13-2.14 (the scheme PyElastica implements), with Delta^h the
difference of neighbouring values with zeros beyond the ends and A^h the average:

    f   = Delta^h( Q^T S (sigma - sigma^) / e )                      on the nodes, world frame
    tau = Delta^h( B (kappa - kappa^) / eps^3 )
        + A^h( kappa x B (kappa - kappa^) D^ / eps^3 )
        + (Q t x S (sigma - sigma^)) l^
        + (J omega / e) x omega + (J omega / e^2) de/dt                on the elements, material

with e the element dilatation and eps the Voronoi dilatation. Each function returns forces and
torques; `jaxiil.rod.step` sums them.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from jaxiil.rod import math as rm
from jaxiil.rod.geometry import Geometry
from jaxiil.rod.strains import curvature, shear_strain
from jaxiil.rod.types import RodParams, RodState


def _difference(a: jax.Array) -> jax.Array:
    """Delta^h: (3, m, *B) -> (3, m+1, *B): out_0 = a_0, out_i = a_i - a_{i-1}, out_m = -a_{m-1}."""
    pad = jnp.zeros_like(a[:, :1])
    return jnp.concatenate([a, pad], axis=1) - jnp.concatenate([pad, a], axis=1)


def _average(a: jax.Array) -> jax.Array:
    """A^h: (3, m, *B) -> (3, m+1, *B): the mean of the two neighbours, zero beyond the ends."""
    pad = jnp.zeros_like(a[:, :1])
    return 0.5 * (jnp.concatenate([a, pad], axis=1) + jnp.concatenate([pad, a], axis=1))


def stretch_shear(
    params: RodParams, state: RodState, geom: Geometry
) -> tuple[jax.Array, jax.Array]:
    """Forces on the nodes from shear and stretch, and the couple they exert on the elements.

    Returns:
      forces, (3, n+1, *B), world frame; torques, (3, n, *B), material frame.
    """
    stress = params.shear_stiffness * (shear_strain(state.Q, geom) - params.rest_sigma)
    forces = _difference(rm.matTvec(state.Q, stress) / geom.dilatation)
    torques = rm.cross(rm.matvec(state.Q, geom.tangents), stress) * params.rest_lengths
    return forces, torques


def bend_twist(params: RodParams, state: RodState, geom: Geometry) -> jax.Array:
    """Couples on the elements from bending and twisting, (3, n, *B), material frame."""
    kappa = curvature(params, state.Q)
    couple = params.bend_stiffness * (kappa - params.rest_kappa)
    inv_eps3 = 1.0 / geom.voronoi_dilatation**3
    return _difference(couple * inv_eps3) + _average(
        rm.cross(kappa, couple) * params.rest_voronoi_lengths * inv_eps3
    )


def rigid_body_couples(params: RodParams, state: RodState, geom: Geometry) -> jax.Array:
    """Lagrangian transport and unsteady dilatation of the elements' angular momentum.

    Returns (J w / e) x w + (J w / e) (de/dt) / e, (3, n, *B), material frame.
    """
    j_omega = params.inertia * state.omega / geom.dilatation
    dv = state.v[:, 1:] - state.v[:, :-1]
    dilatation_rate = rm.dot(geom.tangents, dv) / params.rest_lengths
    return rm.cross(j_omega, state.omega) + j_omega * (dilatation_rate / geom.dilatation)


def elastic_energy(params: RodParams, state: RodState, geom: Geometry) -> jax.Array:
    """Strain energy 1/2 sum l^ (s - s^) S (s - s^) + 1/2 sum D^ (k - k^) B (k - k^), (*B), J."""
    ds = shear_strain(state.Q, geom) - params.rest_sigma
    dk = curvature(params, state.Q) - params.rest_kappa
    shear = 0.5 * jnp.sum(rm.dot(ds, params.shear_stiffness * ds) * params.rest_lengths, axis=0)
    bend = 0.5 * jnp.sum(
        rm.dot(dk, params.bend_stiffness * dk) * params.rest_voronoi_lengths, axis=0
    )
    return shear + bend
