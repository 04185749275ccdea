"""IMU observation frames and chip measurements (specific force, angular rate)."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest

from jaxiil import rod
from jaxiil.arm import imu
from jaxiil.rod import math as rm

G = np.array([0.0, 0.0, -9.81])


def test_sensor_elements_follow_the_arc_length():
    assert imu.sensor_elements((0.0, 0.5, 0.74, 1.0), 20) == (0, 10, 14, 19)


def _rod():
    return rod.straight_rod(20, 0.3, 0.012, 1100.0, 1e6, 1e6 / 3, base=(0, 0, 0.32))


def test_hanging_at_rest_the_accelerometers_read_plus_g_up():
    _, s = _rod()
    m = np.asarray(imu.measurements(s, s, 1e-4, jnp.asarray(G), (4, 9, 14, 19)))
    # sensor frame = material frame; d3 points down, so "up" is -d3
    np.testing.assert_allclose(m[:, :3], np.tile([0.0, 0.0, -9.81], (4, 1)), atol=1e-5)
    np.testing.assert_allclose(m[:, 3:], 0.0)
    obs = np.asarray(imu.observation(s, (4, 9, 14, 19))).reshape(4, 3, 3)
    # R maps sensor to world: R @ (reading) is +g up in the world, as deploy's filter assumes
    np.testing.assert_allclose(
        obs @ m[:, :3, None], np.tile([[0.0], [0.0], [9.81]], (4, 1, 1)), atol=1e-5
    )


def test_free_fall_reads_zero_and_the_gyro_reads_the_spin():
    _, s = _rod()
    dt = 1e-3
    w = jnp.broadcast_to(jnp.array([0.3, -0.2, 1.5])[:, None], s.omega.shape)
    later = s.replace(v=s.v + dt * jnp.asarray(G)[:, None], omega=w)
    m = np.asarray(imu.measurements(s, later, dt, jnp.asarray(G), (0, 5, 10, 19)))
    np.testing.assert_allclose(m[:, :3], 0.0, atol=1e-4)
    np.testing.assert_allclose(m[:, 3:], np.tile([0.3, -0.2, 1.5], (4, 1)), rtol=1e-6)


def test_a_tilted_sensor_sees_gravity_in_its_own_axes():
    _, s = _rod()
    tilt = rm.rotate_directors(s.Q, jnp.broadcast_to(jnp.array([0.4, 0.0, 0.0])[:, None], (3, 20)))
    st = s.replace(Q=tilt)
    m = np.asarray(imu.measurements(st, st, 1e-4, jnp.asarray(G), (0, 1, 2, 3)))
    q = np.asarray(tilt[:, :, 0])
    np.testing.assert_allclose(m[0, :3], q @ np.array([0.0, 0.0, 9.81]), atol=1e-5)
    assert np.linalg.norm(m[0, :3]) == pytest.approx(9.81, rel=1e-6)
    assert abs(m[0, 1]) > 1.0  # the tilt about d1 moved gravity onto d2
