"""Boundary conditions: a clamp holding node 0 and element 0 at a (moving) base pose.

The clamp is imposed as PyElastica's fixed constraint is: after every kinematic update the
clamped node and element are set to the base pose, and after every dynamic update their
velocities to the base's. The base moves at constant velocity within a substep.
"""

from __future__ import annotations

import jax

from jaxiil.rod import math as rm
from jaxiil.rod.types import BasePose, RodState


def advance_base(base: BasePose, dt) -> BasePose:
    """The base pose a time dt later, at constant linear and angular velocity."""
    return base.replace(
        position=base.position + dt * base.velocity,
        directors=rm.rotate_directors(base.directors, dt * base.omega),
    )


def clamp_pose(state: RodState, base: BasePose) -> RodState:
    """Node 0 at the base position and element 0 in the base frame."""
    return state.replace(
        x=state.x.at[:, 0].set(base.position), Q=state.Q.at[:, :, 0].set(base.directors)
    )


def clamp_rates(state: RodState, base: BasePose) -> RodState:
    """Node 0 and element 0 moving with the base."""
    return state.replace(
        v=state.v.at[:, 0].set(base.velocity), omega=state.omega.at[:, 0].set(base.omega)
    )


def base_at_rest(state: RodState) -> BasePose:
    """A fixed clamp at the rod's current node 0 and element 0."""
    zeros = jax.numpy.zeros_like(state.x[:, 0])
    return BasePose(position=state.x[:, 0], directors=state.Q[:, :, 0], velocity=zeros, omega=zeros)


def clamp_node(state: RodState, base: BasePose) -> RodState:
    """Node 0 at the base position (element 0 left to the boundary couple)."""
    return state.replace(x=state.x.at[:, 0].set(base.position))


def clamp_node_rate(state: RodState, base: BasePose) -> RodState:
    """Node 0 moving with the base."""
    return state.replace(v=state.v.at[:, 0].set(base.velocity))


def clamp_couple(params, state: RodState, base: BasePose) -> jax.Array:
    """Couple on element 0 from the half element of rod between the clamp and its centre.

    Holding element 0's frame rigidly at the base pose (PyElastica's fixed constraint) clamps
    the slope at the element's centre, l^/2 into the rod, which makes a cantilever's
    deflection converge only at first order in 1/n (-2.9 % at n = 50). Here node 0 is held at
    the base and element 0 is held by the bending/twist stiffness of the half element that
    separates the clamp (at s = 0) from its centre (at s = l^/2): a boundary Voronoi domain of
    length l^0 / 2 whose couple enters the same Delta^h and A^h sums as the interior ones.

    Returns:
      torques on the elements, material frame, (3, n, *B), nonzero on element 0 only.
    """
    half = 0.5 * params.rest_lengths[0]
    # the rotation axis is the same in both frames, so kappa is element 0's material vector
    kappa = rm.relative_rotation_vector(state.Q[:, :, 0], base.directors) / half
    # a pre-curved rod is curved from s = 0: the half element takes the first rest curvature
    couple = params.bend_stiffness[:, 0] * (kappa - params.rest_kappa[:, 0])
    torque0 = -couple + 0.5 * rm.cross(kappa, couple) * half
    return jax.numpy.zeros_like(state.omega).at[:, 0].set(torque0)


def clamp_energy(params, state: RodState, base: BasePose) -> jax.Array:
    """Strain energy of the half element held by `clamp_couple`, (*B), joules."""
    half = 0.5 * params.rest_lengths[0]
    dk = (
        rm.relative_rotation_vector(state.Q[:, :, 0], base.directors) / half
        - params.rest_kappa[:, 0]
    )
    return 0.5 * rm.dot(dk, params.bend_stiffness[:, 0] * dk) * half
