"""The rigid object: shapes as unions of cylinders, its dynamics and its contact with the ground.

A shape is k capped cylinders ("parts") fixed in the body frame, which is centred on the
centre of mass. The arm touches the parts through the rod's cylinder contact, which returns
the reaction force and torque on each part; the ground pushes on rim points of every part
(the rims of both caps and a middle ring, 8 points each) with a penalty spring-damper and
regularised Coulomb friction. The body is integrated as the rod is (position Verlet): a half
kinematic step, forces at the midpoint pose, a velocity update, another half step.

Shapes (radius r and height h are the config's `object.radius` and `object.height`):
- cylinder: one part, radius r, height h, standing (the training object);
- box: a square block 2r x 2r x h, as a central cylinder of radius r and four corner
  cylinders of radius r/2 (their union is the square with rounded corners and bulging sides);
- bottle: a body (radius r, 0.65 h), a shoulder (0.7 r, 0.1 h) and a neck (0.4 r, 0.25 h);
- spheres: a cluster of four balls of radius r/2 (three on the ground, one on top), each
  approximated by a cylinder as tall as it is wide;
- capsule: a cylinder of radius r/2 and length h lying on the ground (axis horizontal).

The functions a substep calls (`world_cylinders`, `half_kinematic`, `ground_wrench`,
`arm_wrench`, `dynamic`) are written on the rod's layout: every array may carry trailing batch
axes *B after the shapes documented (none for one env), which is how
`BlindGraspEnv.step_batch` runs a batch of objects without vmap.

Ground constants scale with the mass, so any sampled mass integrates stably at dt = 1e-4:
the bottom points together give a vertical frequency of GROUND_OMEGA (omega dt = 0.06).
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
from flax import struct

from jaxiil.rod import math as rm

GROUND_OMEGA = 600.0  # rad/s, vertical frequency of the object on the ground
GROUND_ZETA = 0.5  # damping ratio of that mode
GROUND_FRICTION_DAMPING = 0.3  # viscous friction slope below sliding, as a share of m / dt
RING_POINTS = 8
# shapes whose wrapping axis is the body's x axis (lying); the others wrap around body z
_WRAP_X = ("capsule",)


@struct.dataclass
class Parts:
    """The object's cylinders in the body frame (centred on the centre of mass).

    Attributes:
      offset: part centres, (3, k), metres.
      axis: unit axes, (3, k).
      radius: (k,), metres.
      half_length: (k,), metres.
    """

    offset: jax.Array
    axis: jax.Array
    radius: jax.Array
    half_length: jax.Array


@struct.dataclass
class ObjectBody:
    """Mass properties and geometry of a sampled object (constant over an episode).

    Attributes:
      parts: the cylinders.
      mass: kg, ().
      inertia: inertia about the centre of mass, body frame, (3, 3), kg m^2.
      inertia_inv: its inverse, (3, 3).
      friction: arm-object Coulomb coefficient, ().
      ground_friction: object-ground Coulomb coefficient, ().
      rim: ground contact points, body frame, (3, m).
      wrap_axis: the body axis the arm wraps around, (3,).
    """

    parts: Parts
    mass: jax.Array
    inertia: jax.Array
    inertia_inv: jax.Array
    friction: jax.Array
    ground_friction: jax.Array
    rim: jax.Array
    wrap_axis: jax.Array


@struct.dataclass
class ObjectState:
    """Pose and velocity of the object.

    Attributes:
      position: centre of mass, (3,), metres, world.
      rotation: body-to-world rotation, (3, 3) (columns: the body axes in the world).
      velocity: (3,) m/s; omega: angular velocity, world frame, (3,) rad/s.
      up0: the body-frame vector that pointed up at reset, (3,) (to tell it fell over).
      height0: centre-of-mass height at reset, () metres (the lift test's reference).
    """

    position: jax.Array
    rotation: jax.Array
    velocity: jax.Array
    omega: jax.Array
    up0: jax.Array
    height0: jax.Array


def _mv(m: jax.Array, v: jax.Array) -> jax.Array:
    """m @ v for a matrix m (3, 3, *B) and a vector v (3, *B) or k of them (3, k, *B).

    Written as broadcast products (under vmap tiny dot products are slow on CPU, see
    `jaxiil.rod.math`), on the rod's layout: *B are trailing batch axes (none for one env).
    """
    if v.ndim == m.ndim:  # v holds k vectors: broadcast m over that axis
        m = m[:, :, None]
    return m[:, 0] * v[0] + m[:, 1] * v[1] + m[:, 2] * v[2]


def _mtv(m: jax.Array, v: jax.Array) -> jax.Array:
    """m^T @ v for a matrix (3, 3, *B) and a vector (3, *B)."""
    return m[0] * v[0] + m[1] * v[1] + m[2] * v[2]


def _cross(a: jax.Array, b: jax.Array) -> jax.Array:
    """a x b for vectors (3, *B), elementwise."""
    return jnp.stack(
        [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
    )


def _part_list(shape: str, r, h):
    """(centre xyz, axis xyz, radius, half length) of each part, before centring."""
    z = (0.0, 0.0, 1.0)
    if shape == "cylinder":
        return [((0.0, 0.0, 0.5 * h), z, r, 0.5 * h)]
    if shape == "box":
        c = 0.5 * r
        corners = [
            ((sx * c, sy * c, 0.5 * h), z, 0.5 * r, 0.5 * h)
            for sx in (-1.0, 1.0)
            for sy in (-1.0, 1.0)
        ]
        return [((0.0, 0.0, 0.5 * h), z, r, 0.5 * h)] + corners
    if shape == "bottle":
        return [
            ((0.0, 0.0, 0.325 * h), z, r, 0.325 * h),
            ((0.0, 0.0, 0.7 * h), z, 0.7 * r, 0.05 * h),
            ((0.0, 0.0, 0.875 * h), z, 0.4 * r, 0.125 * h),
        ]
    if shape == "spheres":
        b = 0.5 * r
        ring = [
            ((b * 2 / math.sqrt(3) * math.cos(a), b * 2 / math.sqrt(3) * math.sin(a), b), z, b, b)
            for a in (0.0, 2 * math.pi / 3, 4 * math.pi / 3)
        ]
        return ring + [((0.0, 0.0, b * (1.0 + 1.63)), z, b, b)]
    if shape == "capsule":
        return [((0.0, 0.0, 0.5 * r), (1.0, 0.0, 0.0), 0.5 * r, 0.5 * h)]
    raise ValueError(f"unknown object shape {shape!r}")


def n_parts(shape: str) -> int:
    """Number of cylinders of a shape."""
    return len(_part_list(shape, 1.0, 1.0))


def _perpendiculars(axis):
    """Two unit vectors orthogonal to each axis, (3, k) each."""
    helper = jnp.where(
        jnp.abs(axis[2:3]) < 0.9, jnp.array([[0.0], [0.0], [1.0]]), jnp.array([[1.0], [0.0], [0.0]])
    )
    e1 = rm.cross(axis, jnp.broadcast_to(helper, axis.shape))
    e1 = e1 / rm.norm(e1)
    return e1, rm.cross(axis, e1)


def make_body(
    shape: str, radius, height, mass, friction, ground_friction
) -> tuple[ObjectBody, jax.Array]:
    """Geometry and mass properties of a shape (traceable in its sizes, for randomisation).

    Args:
      shape: one of `jaxiil.arm.config.SHAPES` (static).
      radius, height: the shape's size, metres; mass: kg; friction, ground_friction: Coulomb.
    Returns:
      (the body, the centre-of-mass height when it stands on the ground upright, ()).
    """
    parts = _part_list(shape, radius, height)
    centre = jnp.stack([jnp.stack([jnp.asarray(c, jnp.float32) for c in p[0]]) for p in parts], 1)
    axis = jnp.stack([jnp.asarray(p[1], jnp.float32) for p in parts], 1)
    rad = jnp.stack([jnp.asarray(p[2], jnp.float32) for p in parts])
    half = jnp.stack([jnp.asarray(p[3], jnp.float32) for p in parts])
    volume = math.pi * rad**2 * 2.0 * half
    m_part = mass * volume / jnp.sum(volume)
    com = jnp.sum(centre * m_part, axis=1) / mass
    offset = centre - com[:, None]
    # solid cylinders: m r^2 / 2 about the axis, m (3 r^2 + l^2) / 12 across; parallel axes
    i_axial = 0.5 * m_part * rad**2
    i_cross = m_part * (3.0 * rad**2 + (2.0 * half) ** 2) / 12.0
    eye = jnp.eye(3)
    aa = jnp.einsum("ik,jk->kij", axis, axis)
    dd = jnp.einsum("ik,jk->kij", offset, offset)
    d2 = jnp.sum(offset**2, axis=0)
    inertia = jnp.sum(
        i_cross[:, None, None] * (eye - aa)
        + i_axial[:, None, None] * aa
        + m_part[:, None, None] * (d2[:, None, None] * eye - dd),
        axis=0,
    )
    e1, e2 = _perpendiculars(axis)
    angles = jnp.arange(RING_POINTS) * (2.0 * math.pi / RING_POINTS)
    ring = (
        jnp.cos(angles)[None, None, :] * e1[:, :, None]
        + jnp.sin(angles)[None, None, :] * e2[:, :, None]
    ) * rad[None, :, None]
    levels = jnp.array([-1.0, 0.0, 1.0])
    rim = (
        offset[:, :, None, None]
        + axis[:, :, None, None] * half[None, :, None, None] * levels[None, None, :, None]
        + ring[:, :, None, :]
    )
    rim = rim.reshape(3, -1)
    wrap = jnp.array([1.0, 0.0, 0.0]) if shape in _WRAP_X else jnp.array([0.0, 0.0, 1.0])
    body = ObjectBody(
        parts=Parts(offset=offset, axis=axis, radius=rad, half_length=half),
        mass=jnp.asarray(mass, jnp.float32),
        inertia=inertia,
        inertia_inv=jnp.linalg.inv(inertia),
        friction=jnp.asarray(friction, jnp.float32),
        ground_friction=jnp.asarray(ground_friction, jnp.float32),
        rim=rim,
        wrap_axis=wrap,
    )
    return body, -jnp.min(rim[2])


def footprint_radius(body: ObjectBody) -> jax.Array:
    """Radius of a vertical cylinder about the centre of mass enclosing the object, ()."""
    horizontal = jnp.sqrt(body.rim[0] ** 2 + body.rim[1] ** 2)
    return jnp.max(horizontal)


def yaw_rotation(yaw) -> jax.Array:
    """Rotation about world z by `yaw` radians, (3, 3)."""
    c, s = jnp.cos(yaw), jnp.sin(yaw)
    return jnp.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def place(body: ObjectBody, xy: jax.Array, yaw, com_height) -> ObjectState:
    """The object at rest on the ground at horizontal position xy (2,), turned by yaw.

    The state takes the float type of `com_height` (the env's), whatever xy and yaw come as:
    a float32 placement from a log must not turn a float64 env's object float32."""
    dtype = jnp.result_type(com_height, jnp.zeros(()).dtype)
    xy, yaw = jnp.asarray(xy, dtype), jnp.asarray(yaw, dtype)
    rotation = yaw_rotation(yaw)
    position = jnp.concatenate([xy, jnp.reshape(com_height, (1,)).astype(dtype)])
    zeros = jnp.zeros(3)
    return ObjectState(
        position=position,
        rotation=rotation,
        velocity=zeros,
        omega=zeros,
        up0=rotation.T @ jnp.array([0.0, 0.0, 1.0]),
        height0=com_height,
    )


def world_cylinders(body: ObjectBody, state: ObjectState):
    """The parts in the world: (centres (3, k), axes (3, k), velocities (3, k), omega (3, k))."""
    lever = _mv(state.rotation, body.parts.offset)
    centre = state.position[:, None] + lever
    axis = _mv(state.rotation, body.parts.axis)
    omega = jnp.broadcast_to(state.omega[:, None], lever.shape)
    velocity = state.velocity[:, None] + rm.cross(omega, lever)
    return centre, axis, velocity, omega


def half_kinematic(state: ObjectState, half_dt) -> ObjectState:
    """Advance the pose by half_dt at the current velocities."""
    turn = rm.rotation_matrix(state.omega * half_dt)
    return state.replace(
        position=state.position + half_dt * state.velocity, rotation=_mv(turn, state.rotation)
    )


def ground_wrench(body: ObjectBody, state: ObjectState, dt, ground_z=0.0):
    """Force (3,) and torque about the centre of mass (3,) of the ground on the object."""
    lever = _mv(state.rotation, body.rim)
    z = state.position[2] + lever[2] - ground_z
    pen = jnp.maximum(-z, 0.0)
    v = state.velocity[:, None] + rm.cross(
        jnp.broadcast_to(state.omega[:, None], lever.shape), lever
    )
    n_bottom = jnp.sum(jnp.abs(body.rim[2] - jnp.min(body.rim[2], axis=0)) < 1e-6, axis=0)
    k = body.mass * GROUND_OMEGA**2 / n_bottom
    c = 2.0 * GROUND_ZETA * body.mass * GROUND_OMEGA / n_bottom
    gamma = GROUND_FRICTION_DAMPING * body.mass / (dt * n_bottom)
    f_n = jnp.where(pen > 0.0, jnp.maximum(k * pen - c * v[2], 0.0), 0.0)
    v_t = v.at[2].set(0.0)
    speed = rm.safe_norm(v_t)
    mag = jnp.minimum(body.ground_friction * f_n, gamma * speed)
    f_t = -mag * v_t / jnp.where(speed > 0.0, speed, 1.0)
    f = f_t.at[2].add(f_n)
    return jnp.sum(f, axis=1), jnp.sum(rm.cross(lever, f), axis=1)


def arm_wrench(body: ObjectBody, state: ObjectState, reaction_force, reaction_torque):
    """Force and torque about the centre of mass from the rod's reactions on the parts.

    Args:
      reaction_force, reaction_torque: (3, k) from the rod's cylinder contact (torques about
        each part's centre).
    """
    lever = _mv(state.rotation, body.parts.offset)
    torque = jnp.sum(reaction_torque + rm.cross(lever, reaction_force), axis=1)
    return jnp.sum(reaction_force, axis=1), torque


def dynamic(body: ObjectBody, state: ObjectState, force, torque, gravity, dt) -> ObjectState:
    """Velocity update from the total force (3,) and torque (3,) (Euler's equations)."""
    r = state.rotation
    # world-frame inertia R I R^T applied as R (I (R^T w)): three small products, no 3x3 @ 3x3
    momentum = _mv(r, _mv(body.inertia, _mtv(r, state.omega)))
    rate = _mv(r, _mv(body.inertia_inv, _mtv(r, torque - _cross(state.omega, momentum))))
    return state.replace(
        velocity=state.velocity + dt * (force / body.mass + gravity),
        omega=state.omega + dt * rate,
    )


def tilt_cosine(state: ObjectState) -> jax.Array:
    """Cosine of the angle between the object's reset "up" and the world's up, ()."""
    return _mv(state.rotation, state.up0)[2]


def wrap_axis_world(body: ObjectBody, state: ObjectState) -> jax.Array:
    """The axis the arm wraps around, in the world, (3,)."""
    return _mv(state.rotation, body.wrap_axis)
