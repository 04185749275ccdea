"""Strains of analytically known shapes: a stretched rod, a circular arc, a twisted rod."""

import jax.numpy as jnp
import numpy as np
import pytest

from jaxiil.rod.geometry import geometry, straight_rod
from jaxiil.rod.strains import curvature, shear_strain


@pytest.mark.parametrize("n", [10, 40])
def test_stretched_rod_has_axial_strain(x64, n):
    params, state = straight_rod(n, 0.3, 0.01, 1000.0, 1e6, 3e5)
    x = state.x.at[2].multiply(1.02)
    sigma = shear_strain(state.Q, geometry(params, x))
    np.testing.assert_allclose(np.asarray(sigma[2]), 0.02, atol=1e-12)
    np.testing.assert_allclose(np.asarray(sigma[:2]), 0.0, atol=1e-12)


@pytest.mark.parametrize("n", [10, 40])
def test_circular_arc_has_curvature_one_over_radius(x64, n):
    # directors of an arc of radius R in the x-z plane, bending about d2 = y
    R, L = 0.2, 0.3
    params, state = straight_rod(
        n, L, 0.01, 1000.0, 1e6, 3e5, direction=(0, 0, 1), normal=(1, 0, 0)
    )
    s_mid = (np.arange(n) + 0.5) * L / n
    ang = s_mid / R
    d3 = np.stack([np.sin(ang), np.zeros(n), np.cos(ang)])
    d1 = np.stack([np.cos(ang), np.zeros(n), -np.sin(ang)])
    d2 = np.cross(d3.T, d1.T).T
    Q = jnp.asarray(np.stack([d1, d2, d3]))
    kappa = np.asarray(curvature(params, Q))
    np.testing.assert_allclose(kappa[1], 1.0 / R, rtol=1e-10)
    np.testing.assert_allclose(kappa[[0, 2]], 0.0, atol=1e-10)


def test_twisted_rod_has_twist_rate(x64):
    n, L, rate = 20, 0.3, 5.0
    params, state = straight_rod(
        n, L, 0.01, 1000.0, 1e6, 3e5, direction=(0, 0, 1), normal=(1, 0, 0)
    )
    ang = (np.arange(n) + 0.5) * L / n * rate
    d1 = np.stack([np.cos(ang), np.sin(ang), np.zeros(n)])
    d2 = np.stack([-np.sin(ang), np.cos(ang), np.zeros(n)])
    d3 = np.stack([np.zeros(n), np.zeros(n), np.ones(n)])
    kappa = np.asarray(curvature(params, jnp.asarray(np.stack([d1, d2, d3]))))
    np.testing.assert_allclose(kappa[2], rate, rtol=1e-10)
