"""The rod's pytrees: static-in-shape parameters, dynamic state, loads, obstacles, contact.

Shapes use the package layout (see `jaxiil.rod.math`): components first, then nodes or
elements, then batch axes `*B` (none for a single rod). `n` is the number of elements; a rod
has n + 1 nodes and n - 1 interior (Voronoi) nodes.

Every field is an array, so `jax.vmap` over a stack of parameters gives domain randomisation
for free, and stacking along the last axis (`stack_trees`) gives the batch-minor layout that
the kernels are fastest in. The only static field is the element count.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct


@struct.dataclass
class RodParams:
    """Material and rest geometry of a discrete Cosserat rod (Gazzola et al. 2018, sec. 2).

    Attributes:
      rest_lengths: rest element lengths l^, (n, *B), metres.
      rest_voronoi_lengths: rest Voronoi lengths D^ = (l^_i + l^_{i+1}) / 2, (n-1, *B).
      radius: element radii, (n, *B), metres (contact surface and cross-section).
      element_mass: element masses rho A l^, (n, *B), kg.
      node_mass: lumped node masses, half of each adjacent element, (n+1, *B), kg.
      inertia: diagonal of the mass second moment of area rho I l^, (3, n, *B), kg m^2.
      shear_stiffness: diagonal of S = diag(alpha_c G A, alpha_c G A, E A), (3, n, *B), N.
      bend_stiffness: diagonal of B = diag(E I1, E I2, G J) at the Voronoi nodes
        (length-weighted average of the two elements), (3, n-1, *B), N m^2.
      rest_sigma: rest shear/stretch strains, (3, n, *B).
      rest_kappa: rest curvatures (a pre-curved rod), (3, n-1, *B), 1/m.
      damping: linear damping rate nu: free velocities decay as exp(-nu t), (*B), 1/s.
      gravity: gravitational acceleration, (3, *B), m/s^2.
      n_elem: number of elements (static).
    """

    rest_lengths: jax.Array
    rest_voronoi_lengths: jax.Array
    radius: jax.Array
    element_mass: jax.Array
    node_mass: jax.Array
    inertia: jax.Array
    shear_stiffness: jax.Array
    bend_stiffness: jax.Array
    rest_sigma: jax.Array
    rest_kappa: jax.Array
    damping: jax.Array
    gravity: jax.Array
    n_elem: int = struct.field(pytree_node=False, default=20)

    @property
    def length(self) -> jax.Array:
        """Total rest length, (*B)."""
        return jnp.sum(self.rest_lengths, axis=0)


@struct.dataclass
class RodState:
    """Dynamic state of a rod.

    Attributes:
      x: node positions, (3, n+1, *B), metres, world frame.
      v: node velocities, (3, n+1, *B), m/s, world frame.
      Q: element directors, rows d1, d2, d3 (d3 the tangent at rest), (3, 3, n, *B).
      omega: element angular velocities in the material frame, (3, n, *B), rad/s.
      t: simulated time, (*B), seconds.
      blown_up: whether this rod's simulation has blown up (non-finite or runaway); a blown-up
        rod is frozen at its last good state, (*B), bool.
    """

    x: jax.Array
    v: jax.Array
    Q: jax.Array
    omega: jax.Array
    t: jax.Array
    blown_up: jax.Array


@struct.dataclass
class Loads:
    """External loads held over a substep (all optional; zeros when absent).

    Attributes:
      node_forces: point forces on the nodes, world frame, (3, n+1, *B), N.
      element_forces: distributed forces integrated over each element (N), world frame,
        (3, n, *B); split equally between the element's two nodes.
      element_torques: torques on elements, world frame, (3, n, *B), N m.
      element_couples: couples on elements in the material frame, (3, n, *B), N m.
    """

    node_forces: jax.Array | None = None
    element_forces: jax.Array | None = None
    element_torques: jax.Array | None = None
    element_couples: jax.Array | None = None


@struct.dataclass
class BasePose:
    """Pose and velocity of a moving clamp holding node 0 and element 0.

    Attributes:
      position: clamp position, (3, *B), metres.
      directors: clamp frame, rows d1, d2, d3, (3, 3, *B).
      velocity: clamp velocity, (3, *B), m/s.
      omega: clamp angular velocity in its own frame, (3, *B), rad/s.
    """

    position: jax.Array
    directors: jax.Array
    velocity: jax.Array
    omega: jax.Array


@struct.dataclass
class Cylinders:
    """Rigid finite cylinders with flat end caps, k of them.

    Attributes:
      center: centres, (3, k, *B), metres.
      axis: unit axes, (3, k, *B).
      radius: radii, (k, *B).
      half_length: half of the length along the axis, (k, *B).
      friction: Coulomb coefficients, (k, *B).
      velocity: linear velocity of each cylinder, (3, k, *B) (zero for fixed ones).
      omega: angular velocity of each cylinder, world frame, (3, k, *B).
    """

    center: jax.Array
    axis: jax.Array
    radius: jax.Array
    half_length: jax.Array
    friction: jax.Array
    velocity: jax.Array
    omega: jax.Array


@struct.dataclass
class Planes:
    """Rigid half-spaces bounded by planes, k of them (the ground is one).

    Attributes:
      point: a point on each plane, (3, k, *B).
      normal: unit normals pointing out of the solid, (3, k, *B).
      friction: Coulomb coefficients, (k, *B).
    """

    point: jax.Array
    normal: jax.Array
    friction: jax.Array


@struct.dataclass
class ContactParams:
    """Penalty contact constants, per metre of rod so they do not depend on n.

    Attributes:
      stiffness: normal stiffness per unit rod length, N/m per m (N/m^2).
      damping: normal damping per unit rod length, N s/m per m; acts only while penetrating.
      friction_damping: slope of the regularised Coulomb law below sliding, as a fraction of
        the largest stable value m / dt (1 = the tangential velocity of a node in contact is
        removed in one substep); 0 < value <= 1.
    """

    stiffness: jax.Array
    damping: jax.Array
    friction_damping: jax.Array


def default_contact() -> ContactParams:
    """Contact constants for the reference arm (r = 12 mm, rho = 1100, dt = 1e-4).

    stiffness 2e5 N/m^2: the rod's own weight (~5 N/m) sinks it 25 um (0.2 % of r), and a 1 N
    push spread over one 15 mm element 0.3 mm; the contact frequency sqrt(k / rho A) ~ 600
    rad/s stays far below the rod's stable limit. damping 100 N s/m^2 is about a quarter of the
    critical value 2 sqrt(k rho A), so bounces die out in a few contact periods.
    """
    return ContactParams(
        stiffness=jnp.asarray(2.0e5), damping=jnp.asarray(100.0), friction_damping=jnp.asarray(0.8)
    )


def stack_trees(trees: list, axis: int = -1):
    """Stack pytrees of the same structure along a new batch axis (default: last)."""
    return jax.tree.map(lambda *xs: jnp.stack(xs, axis=axis), *trees)


def unstack_tree(tree, index: int, axis: int = -1):
    """Select one batch entry of a stacked pytree."""
    return jax.tree.map(lambda x: jnp.take(x, index, axis=axis), tree)
