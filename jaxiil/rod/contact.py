"""Penalty contact of the rod's surface with rigid cylinders and planes.

The rod is a chain of capsules (each element a segment of the centreline swollen by its
radius). For each element and obstacle we find the element's point closest to the obstacle,
the gap between the rod surface and the obstacle there, and an outward normal n:

    pen = max(-gap, 0)
    F_n = max(k l pen - c l (v_rel . n), 0)  while pen > 0     (spring-damper, never pulling)
    F_t = -min(mu F_n, gamma |v_t|) v_t / |v_t|                (regularised Coulomb friction)

k and c are per unit rod length (`ContactParams`), so the contact does not stiffen with n.
Below sliding, friction is a viscous law whose slope gamma = friction_damping * m / dt is the
largest a substep can integrate stably: a node in contact then loses (almost) all its
tangential velocity each substep, so a held load creeps at most at a * dt (a the tangential
acceleration the other forces give it), e.g. 0.5 mm/s on a 30 degree slope at dt = 1e-4.
Friction acts on the centreline; it does not spin the rod about its own axis.

Contacts are masks, never branches, so every environment in a batch runs the same code.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from jaxiil.rod import math as rm
from jaxiil.rod.types import ContactParams, Cylinders, Planes, RodParams, RodState


class ContactResult(NamedTuple):
    """What one kind of obstacle does to the rod.

    Fields:
      node_forces: forces on the rod's nodes, (3, n+1, *B), world frame.
      element_forces: the same forces attributed to the elements that bear them, (3, n, *B).
      reaction_force: total force on each obstacle (minus what the rod receives), (3, k, *B).
      reaction_torque: torque on each obstacle about its centre (cylinders), (3, k, *B).
    """

    node_forces: jax.Array
    element_forces: jax.Array
    reaction_force: jax.Array
    reaction_torque: jax.Array


def _friction(
    v_t: jax.Array, normal_force: jax.Array, mu: jax.Array, gamma: jax.Array
) -> jax.Array:
    """Regularised Coulomb force opposing the tangential velocity v_t, (3, *r)."""
    speed = rm.safe_norm(v_t)
    magnitude = jnp.minimum(mu * normal_force, gamma * speed)
    # speed is exactly 0 only when v_t is: the where keeps 0/0 out of forward and backward pass
    direction = v_t / jnp.where(speed > 0.0, speed, 1.0)
    return -magnitude * direction


def _normal_force(pen, v_normal, k, c):
    """Spring-damper magnitude while penetrating, zero otherwise and never attractive."""
    return jnp.where(pen > 0.0, jnp.maximum(k * pen - c * v_normal, 0.0), 0.0)


def _node_radius(params: RodParams) -> jax.Array:
    """Radius at each node: the mean of the adjacent elements', (n+1, *B)."""
    r = params.radius
    return 0.5 * (jnp.concatenate([r[:1], r], 0) + jnp.concatenate([r, r[-1:]], 0))


def _node_length(params: RodParams) -> jax.Array:
    """Rod length each node stands for: half of each adjacent element, (n+1, *B)."""
    h = 0.5 * params.rest_lengths
    pad = jnp.zeros_like(h[:1])
    return jnp.concatenate([h, pad], 0) + jnp.concatenate([pad, h], 0)


def _nodes_to_elements(params: RodParams, node_forces: jax.Array) -> jax.Array:
    """Attribute node forces to the two elements each node belongs to, by length share."""
    share = node_forces / _node_length(params)
    half = 0.5 * params.rest_lengths
    return (share[:, :-1] + share[:, 1:]) * half


def plane_contact(
    params: RodParams, state: RodState, planes: Planes, contact: ContactParams, dt
) -> ContactResult:
    """Contact of the rod with k planes, evaluated at the nodes.

    A flat element resting on a plane touches it along its whole length, so the plane acts on
    every node with the stiffness of the length the node stands for (half of each neighbour).
    """
    r = _node_radius(params)
    w = _node_length(params)
    gamma = contact.friction_damping * params.node_mass / dt
    total = jnp.zeros_like(state.x)
    reactions = []
    for j in range(planes.friction.shape[0]):
        normal = planes.normal[:, j][:, None]
        gap = rm.dot(state.x - planes.point[:, j][:, None], normal) - r
        pen = jnp.maximum(-gap, 0.0)
        v_n = rm.dot(state.v, normal)
        f_n = _normal_force(pen, v_n, contact.stiffness * w, contact.damping * w)
        v_t = state.v - v_n * normal
        f = f_n * normal + _friction(v_t, f_n, planes.friction[j], gamma)
        total = total + f
        reactions.append(-jnp.sum(f, axis=1))
    reaction = jnp.stack(reactions, axis=1)
    return ContactResult(
        total, _nodes_to_elements(params, total), reaction, jnp.zeros_like(reaction)
    )


def closest_to_line(a, b, center, axis):
    """Parameter s in [0, 1] of the point of segment [a, b] closest to the line (center, axis).

    Only the components across the unit axis matter: s minimises |r_perp + s u_perp|. A
    segment parallel to the axis takes its midpoint. Choosing the point by the axis line
    rather than the finite axis segment is what makes this cheap; the end caps are still
    exact, since the distance is then measured to the capped cylinder (`cylinder_distance`).
    Args are (3, *r); returns (*r).
    """
    u = b - a
    r0 = a - center
    u_perp = u - rm.dot(u, axis) * axis
    r_perp = r0 - rm.dot(r0, axis) * axis
    uu = rm.dot(u_perp, u_perp)
    parallel = uu <= 1e-12 * rm.dot(u, u)
    s = -rm.dot(r_perp, u_perp) / jnp.where(parallel, 1.0, uu)
    return jnp.where(parallel, 0.5, jnp.clip(s, 0.0, 1.0))


def cylinder_distance(point, center, axis, radius, half_length):
    """Signed distance from points to a capped cylinder, and the outward unit normal.

    Args:
      point: (3, *r); center, axis: (3, *r) broadcastable; radius, half_length: (*r).
    Returns:
      (distance (*r), negative inside; normal (3, *r)).
    """
    rel = point - center
    z = rm.dot(rel, axis)
    radial = rel - z * axis
    rho = rm.safe_norm(radial)
    n_r = radial / jnp.where(rho > 0.0, rho, 1.0)
    n_z = jnp.sign(z + (z == 0.0)) * axis
    d_r, d_z = rho - radius, jnp.abs(z) - half_length
    out_r, out_z = jnp.maximum(d_r, 0.0), jnp.maximum(d_z, 0.0)
    out_sq = out_r * out_r + out_z * out_z
    outside = out_sq > 0.0
    out_dist = jnp.sqrt(jnp.where(outside, out_sq, 1.0))
    n_out = (out_r * n_r + out_z * n_z) / out_dist
    n_in = jnp.where(d_r > d_z, n_r, n_z)
    distance = jnp.where(outside, out_dist, jnp.maximum(d_r, d_z))
    normal = jnp.where(outside, n_out, n_in)
    return distance, normal


def cylinder_contact(
    params: RodParams, state: RodState, cylinders: Cylinders, contact: ContactParams, dt
) -> ContactResult:
    """Contact of each element (a capsule) with k finite cylinders, end caps included.

    The element's contact point is its point closest to the cylinder's axis line; the force
    found there is shared by the element's two nodes in proportion to the distance (lever rule).
    """
    a, b = state.x[:, :-1], state.x[:, 1:]
    va, vb = state.v[:, :-1], state.v[:, 1:]
    k_l = contact.stiffness * params.rest_lengths
    c_l = contact.damping * params.rest_lengths
    gamma = contact.friction_damping * params.element_mass / dt
    node_total = jnp.zeros_like(state.x)
    elem_total = jnp.zeros_like(state.omega)
    forces, torques = [], []
    for j in range(cylinders.radius.shape[0]):
        center = cylinders.center[:, j][:, None]
        axis = cylinders.axis[:, j][:, None]
        h = cylinders.half_length[j]
        s = closest_to_line(a, b, center, axis)
        point = a + s * (b - a)
        dist, normal = cylinder_distance(point, center, axis, cylinders.radius[j], h)
        pen = jnp.maximum(params.radius - dist, 0.0)
        surface_velocity = cylinders.velocity[:, j][:, None] + rm.cross(
            jnp.broadcast_to(cylinders.omega[:, j][:, None], point.shape), point - center
        )
        v_rel = va + s * (vb - va) - surface_velocity
        v_n = rm.dot(v_rel, normal)
        f_n = _normal_force(pen, v_n, k_l, c_l)
        f = f_n * normal + _friction(v_rel - v_n * normal, f_n, cylinders.friction[j], gamma)
        pad = jnp.zeros_like(f[:, :1])
        node_total = (
            node_total + jnp.concatenate([(1.0 - s) * f, pad], 1) + jnp.concatenate([pad, s * f], 1)
        )
        elem_total = elem_total + f
        forces.append(-jnp.sum(f, axis=1))
        surface_point = point - params.radius * normal
        torques.append(-jnp.sum(rm.cross(surface_point - center, f), axis=1))
    return ContactResult(node_total, elem_total, jnp.stack(forces, 1), jnp.stack(torques, 1))
