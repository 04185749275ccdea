"""The clamp: a moving base carries the rod; a pre-curved rod relaxes to its rest arc."""

import jax.numpy as jnp
import numpy as np

from jaxiil.rod.boundary import base_at_rest
from jaxiil.rod.geometry import straight_rod
from jaxiil.rod.step import Scene

from .conftest import RADIUS, RHO, run


def test_a_base_moving_at_constant_velocity_carries_the_rod_rigidly():
    params, state = straight_rod(10, 0.3, RADIUS, RHO, 1e6, 1e6 / 3, gravity=(0, 0, 0))
    velocity = jnp.asarray([0.05, -0.02, 0.0])
    base = base_at_rest(state).replace(velocity=velocity)
    # start the rod moving with its base, as a manipulator carrying it would
    state = state.replace(v=jnp.broadcast_to(velocity[:, None], state.v.shape))
    scene = Scene(params=params, dt=jnp.asarray(1e-4), base=base)
    final, saved, _ = run(scene, state, 10, 200)  # 0.2 s
    shift = np.asarray(velocity) * 0.2
    np.testing.assert_allclose(np.asarray(final.x[:, 0]), shift, atol=1e-6)
    np.testing.assert_allclose(
        np.asarray(final.x - state.x), np.broadcast_to(shift[:, None], (3, 11)), atol=1e-5
    )


def test_a_spinning_base_turns_the_rod_about_its_axis():
    params, state = straight_rod(
        10, 0.3, RADIUS, RHO, 1e6, 1e6 / 3, damping=20.0, gravity=(0, 0, 0)
    )
    spin = 0.5  # rad/s about the base frame's d3, the rod's axis
    base = base_at_rest(state).replace(omega=jnp.asarray([0.0, 0.0, spin]))
    scene = Scene(params=params, dt=jnp.asarray(1e-4), base=base)
    final, _, _ = run(scene, state, 10, 1000)  # 1 s
    # d1 of the tip element has turned by about spin * t (twist lags a little behind)
    d1_start, d1_end = np.asarray(state.Q[0, :, -1]), np.asarray(final.Q[0, :, -1])
    angle = np.arccos(np.clip(np.dot(d1_start, d1_end), -1, 1))
    assert abs(angle - spin * 1.0) < 0.05
    np.testing.assert_allclose(np.asarray(final.x[:, -1]), np.asarray(state.x[:, -1]), atol=1e-5)


def test_precurved_rod_relaxes_to_its_rest_arc(x64):
    n, L, kappa0 = 40, 0.3, 4.0  # 1/m, bending about d2
    rest = np.zeros((3, n - 1))
    rest[1] = kappa0
    params, state = straight_rod(
        n,
        L,
        RADIUS,
        RHO,
        1e6,
        1e6 / 3,
        direction=(1, 0, 0),
        normal=(0, 0, 1),
        damping=12.0,
        gravity=(0, 0, 0),
        rest_kappa=rest,
    )
    scene = Scene(params=params, dt=jnp.asarray(1e-4), base=base_at_rest(state))
    final, _, _ = run(scene, state, 10, 1500)  # 1.5 s
    phi = kappa0 * L
    # d2 = d3 x d1 = x cross z = -y: dt/ds = (kappa d2) x t = 4 z, the rod bends towards +z
    expected = np.array([np.sin(phi), 0.0, 1 - np.cos(phi)]) / kappa0
    assert np.linalg.norm(np.asarray(final.x[:, -1]) - expected) < 0.005 * L
