"""Strains of the discrete Cosserat rod (Gazzola et al. 2018, eqs. 2.5 and 2.9).

- shear/stretch strain per element, material frame: sigma = e Q t - d3_hat, where e is the
  dilatation and t the unit tangent; sigma = 0 for an unstretched, unsheared element.
- bend/twist strain (curvature) per interior node, material frame:
  kappa = phi / D^, with Q_{i+1} = exp(-[phi]x) Q_i and D^ the rest Voronoi length.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from jaxiil.rod import math as rm
from jaxiil.rod.geometry import Geometry
from jaxiil.rod.types import RodParams


def shear_strain(Q: jax.Array, geom: Geometry) -> jax.Array:
    """sigma = e Q t - (0, 0, 1): directors (3, 3, n, *B) -> (3, n, *B)."""
    s = geom.dilatation * rm.matvec(Q, geom.tangents)
    return s - jnp.asarray([0.0, 0.0, 1.0], s.dtype).reshape((3,) + (1,) * (s.ndim - 1))


def curvature(params: RodParams, Q: jax.Array) -> jax.Array:
    """kappa at the n-1 interior nodes: directors (3, 3, n, *B) -> (3, n-1, *B), 1/m."""
    return rm.relative_rotation_vector(Q[:, :, 1:], Q[:, :, :-1]) / params.rest_voronoi_lengths
