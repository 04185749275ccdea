"""Building rods and measuring their current geometry (element lengths, tangents, dilatations).

Rest quantities follow PyElastica's `straight_rod` factory (Gazzola et al. 2018, sec. 2 and
eq. 3.x): circular cross-section A = pi r^2, I1 = I2 = A^2 / (4 pi), J = 2 I1, node masses
lumped half-and-half from the elements, bend stiffness averaged to the Voronoi nodes weighted
by the rest lengths, and the Timoshenko shear coefficient alpha_c = 27/28 (Kaneko 1975, the
value PyElastica uses for Poisson ratio 0.5).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxiil.rod import math as rm
from jaxiil.rod.types import RodParams, RodState

SHEAR_COEFFICIENT = 27.0 / 28.0


class Geometry(NamedTuple):
    """Current geometry of a rod, recomputed from the state each substep.

    Fields:
      edges: x_{i+1} - x_i, (3, n, *B).
      lengths: |edges|, (n, *B).
      tangents: unit edges, (3, n, *B).
      dilatation: lengths / rest lengths, (n, *B).
      voronoi_dilatation: Voronoi lengths / rest Voronoi lengths, (n-1, *B).
    """

    edges: jax.Array
    lengths: jax.Array
    tangents: jax.Array
    dilatation: jax.Array
    voronoi_dilatation: jax.Array


def geometry(params: RodParams, x: jax.Array) -> Geometry:
    """Geometry of the rod with node positions x, (3, n+1, *B)."""
    edges = x[:, 1:] - x[:, :-1]
    lengths = rm.norm(edges)
    tangents = edges / lengths
    dilatation = lengths / params.rest_lengths
    voronoi = 0.5 * (lengths[1:] + lengths[:-1])
    return Geometry(edges, lengths, tangents, dilatation, voronoi / params.rest_voronoi_lengths)


def _frame(direction, normal) -> np.ndarray:
    """Rows d1 = normal, d2 = d3 x d1, d3 = direction, after Gram-Schmidt, (3, 3)."""
    d3 = np.asarray(direction, dtype=np.float64)
    d3 = d3 / np.linalg.norm(d3)
    d1 = np.asarray(normal, dtype=np.float64)
    d1 = d1 - np.dot(d1, d3) * d3
    if np.linalg.norm(d1) < 1e-9:
        raise ValueError("rod normal must not be parallel to its direction")
    d1 = d1 / np.linalg.norm(d1)
    d2 = np.cross(d3, d1)
    return np.stack([d1, d2, d3])


def straight_rod(
    n_elem: int,
    length: float,
    radius: float | np.ndarray,
    density: float,
    youngs_modulus: float,
    shear_modulus: float,
    base=(0.0, 0.0, 0.0),
    direction=(0.0, 0.0, -1.0),
    normal=(1.0, 0.0, 0.0),
    damping: float = 0.0,
    gravity=(0.0, 0.0, -9.81),
    rest_kappa: np.ndarray | None = None,
    dtype=None,
) -> tuple[RodParams, RodState]:
    """A straight rod at rest, with its parameters (one rod, no batch axes).

    Args:
      n_elem: number of elements n.
      length: rest length, metres.
      radius: radius, metres: a scalar or one value per element (a tapered arm), (n,).
      density: kg/m^3.
      youngs_modulus, shear_modulus: E and G, Pa.
      base: position of node 0, metres.
      direction: the rod's direction from node 0 (d3).
      normal: d1, made orthogonal to direction.
      damping: linear damping rate nu, 1/s.
      gravity: m/s^2.
      rest_kappa: rest curvatures in the material frame, (3, n-1), 1/m (None: straight at rest).
        The returned state is still straight; it relaxes towards the curved rest shape.
      dtype: floating dtype (default: JAX's default float, float32 unless x64 is enabled).

    Returns:
      (params, state) with arrays shaped as documented in `jaxiil.rod.types`.
    """
    if n_elem < 2:
        raise ValueError("a rod needs at least 2 elements")
    dtype = dtype or jnp.zeros(()).dtype
    frame = _frame(direction, normal)
    d3 = frame[2]
    s = np.linspace(0.0, length, n_elem + 1)
    x = np.asarray(base, dtype=np.float64)[:, None] + d3[:, None] * s[None, :]
    rest_lengths = np.full(n_elem, length / n_elem)
    kappa0 = np.zeros((3, n_elem - 1)) if rest_kappa is None else np.asarray(rest_kappa, float)
    if kappa0.shape != (3, n_elem - 1):
        raise ValueError(f"rest_kappa must have shape (3, {n_elem - 1}), got {kappa0.shape}")

    def arr(a):
        return jnp.asarray(a, dtype=dtype)

    # material quantities in jnp, so that gradients flow to radius, density, E and G
    r = jnp.broadcast_to(arr(radius), (n_elem,))
    area = jnp.pi * r**2
    second_moment = area**2 / (4.0 * jnp.pi)
    polar = 2.0 * second_moment
    element_mass = density * area * arr(rest_lengths)
    zero = jnp.zeros((1,), element_mass.dtype)
    node_mass = 0.5 * (
        jnp.concatenate([element_mass, zero]) + jnp.concatenate([zero, element_mass])
    )
    inertia = density * arr(rest_lengths) * jnp.stack([second_moment, second_moment, polar])
    shear = jnp.stack(
        [
            SHEAR_COEFFICIENT * shear_modulus * area,
            SHEAR_COEFFICIENT * shear_modulus * area,
            youngs_modulus * area,
        ]
    )
    bend_elem = jnp.stack(
        [youngs_modulus * second_moment, youngs_modulus * second_moment, shear_modulus * polar]
    )
    w = arr(rest_lengths)
    bend = (bend_elem[:, 1:] * w[1:] + bend_elem[:, :-1] * w[:-1]) / (w[1:] + w[:-1])

    params = RodParams(
        rest_lengths=arr(rest_lengths),
        rest_voronoi_lengths=arr(0.5 * (rest_lengths[1:] + rest_lengths[:-1])),
        radius=r,
        element_mass=element_mass,
        node_mass=node_mass,
        inertia=inertia,
        shear_stiffness=shear,
        bend_stiffness=bend,
        rest_sigma=arr(np.zeros((3, n_elem))),
        rest_kappa=arr(kappa0),
        damping=arr(damping),
        gravity=arr(gravity),
        n_elem=n_elem,
    )
    Q = np.broadcast_to(frame[:, :, None], (3, 3, n_elem))
    state = RodState(
        x=arr(x),
        v=arr(np.zeros((3, n_elem + 1))),
        Q=arr(Q),
        omega=arr(np.zeros((3, n_elem))),
        t=arr(0.0),
        blown_up=jnp.asarray(False),
    )
    return params, state


def arc_length_positions(params: RodParams) -> jax.Array:
    """Rest arc length of each node from node 0, (n+1, *B)."""
    zero = jnp.zeros_like(params.rest_lengths[:1])
    return jnp.concatenate([zero, jnp.cumsum(params.rest_lengths, axis=0)], axis=0)
