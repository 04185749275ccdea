"""The base PID: a step of the target is followed within the designed settling time/overshoot."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.linalg import expm

from jaxiil.arm import base as bs

DT = 1e-4


def _step_response(gains, step, duration):
    b = bs.base_at(jnp.zeros(3), gains).replace(target=jnp.asarray(step))

    def body(b, _):
        b = bs.pid_step(b, gains, DT)
        return b, b.position

    _, xs = jax.lax.scan(body, b, None, length=int(round(duration / DT)))
    return np.asarray(xs)


def _settling(t, y, final, band=0.02):
    outside = np.abs(y - final) > band * abs(final)
    return t[np.nonzero(outside)[0][-1] + 1] if outside.any() else 0.0


@pytest.mark.parametrize("ts,os_", [(0.4, 0.05), (1.0, 0.15)])
def test_step_meets_designed_settling_time_and_overshoot(ts, os_):
    gains = bs.design_gains(ts, os_, 5.0)
    step = np.array([0.05, -0.03, 0.02])
    xs = _step_response(gains, step, 4.0 * ts)
    t = (np.arange(xs.shape[0]) + 1) * DT
    for axis in range(3):
        y = xs[:, axis]
        overshoot = (np.max(y * np.sign(step[axis])) - abs(step[axis])) / abs(step[axis])
        # the extra real pole only slows and damps the dominant pair a little
        assert 0.5 * os_ < overshoot <= os_
        settle = _settling(t, y, step[axis])
        assert 0.8 * ts < settle < 1.1 * ts
        assert y[-1] == pytest.approx(step[axis], rel=1e-3)


def test_discrete_response_matches_the_continuous_design():
    gains = bs.design_gains(0.4, 0.05, 5.0)
    xs = _step_response(gains, np.array([0.05, 0.0, 0.0]), 1.0)[:, 0]
    # state (int e, x, v): d/dt = [r - x, v, ki int - kp x - kd v]
    a = np.array([[0, -1, 0], [0, 0, 1], [gains.ki, -gains.kp, -gains.kd]], float)
    bvec = np.array([1.0, 0.0, 0.0]) * 0.05
    t_check = np.array([0.05, 0.1, 0.2, 0.3, 0.5, 0.8])
    exact = []
    for t in t_check:
        # x(t) = int_0^t e^{A s} ds b: from the block matrix exponential
        m = np.zeros((4, 4))
        m[:3, :3], m[:3, 3] = a, bvec
        exact.append((expm(m * t)[:3, 3])[1])
    sim = xs[np.round(t_check / DT).astype(int) - 1]
    np.testing.assert_allclose(sim, exact, atol=2e-3 * 0.05)


def test_base_at_rest_stays_and_targets_stay_in_the_workspace():
    gains = bs.design_gains(0.4, 0.05)
    b = bs.base_at(jnp.array([0.1, -0.05, 0.3]), gains)
    for _ in range(200):
        b = bs.pid_step(b, gains, DT)
    np.testing.assert_allclose(np.asarray(b.position), [0.1, -0.05, 0.3], atol=1e-7)
    lo, hi = jnp.array([-0.15, -0.15]), jnp.array([0.15, 0.15])
    target = jnp.array([0.14, 0.0, 0.3])
    target = bs.move_target(target, jnp.array([1.0, -0.5]), 0.1, 0.2, lo, hi)
    np.testing.assert_allclose(np.asarray(target), [0.15, -0.01, 0.3], atol=1e-7)
