"""Sensing and actuation effects on synthetic streams, against analytic answers (no physics)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxiil.reality import actuation, rotations, sensing
from jaxiil.reality import effect_params as ep
from jaxiil.reality.effects import parse_effects

S, DT = 8, 0.2  # samples per control step, control period


def _spin_stream(k=6, rate=0.8):
    """Element frames turning at a constant rate about world z, (K, S, 4, 3, 3), and raw."""
    t = (np.arange(k * S) + 1.0) * DT / S
    ori = rotations.np_axis_angle(np.array([0.0, 0.0, 1.0]), rate * t)  # (K*S, 3, 3)
    ori = np.broadcast_to(ori[:, None], (k * S, 4, 3, 3)).reshape(k, S, 4, 3, 3)
    raw = np.zeros((k, S, 4, 6))
    raw[..., 2] = 9.81
    return np.eye(3)[None].repeat(4, 0), raw, ori, rate


_SENSE = jax.jit(
    lambda p, r0, raw, ori: sensing.sense_sequence(
        p, r0, raw, ori, DT / S, sensing.history_length(DT, S)
    )
)  # one compilation for every test here (the streams share their shapes)


def _sensed(p, r0, raw, ori):
    out = _SENSE(p, jnp.asarray(r0, jnp.float32), jnp.asarray(raw, jnp.float32),
                 jnp.asarray(ori, jnp.float32))  # fmt: skip
    return np.asarray(out, np.float64)


def test_zero_magnitudes_are_the_exact_frames():
    r0, raw, ori, _ = _spin_stream()
    out = _sensed(ep.nominal_effects(), r0, raw, ori)
    np.testing.assert_array_equal(out[1:], ori[:-1, -1].astype(np.float32))


def test_misalignment_rotates_each_sensor_by_the_stated_angle():
    r0, raw, ori, _ = _spin_stream()
    p = ep.resolve(parse_effects("imu_misalignment=7", seed=3))
    out = _sensed(p, r0, raw, ori)
    exact = np.concatenate([r0[None], ori[:-1, -1]])
    np.testing.assert_allclose(rotations.np_geodesic_deg(exact, out), 7.0, atol=2e-3)


@pytest.mark.parametrize("latency_ms", [25.0, 60.0, 130.0])
def test_latency_shifts_the_stream_by_the_stated_time(latency_ms):
    r0, raw, ori, rate = _spin_stream()
    p = ep.resolve(parse_effects(f"sensor_latency={latency_ms}"))
    out = _sensed(p, r0, raw, ori)
    k = np.arange(2, ori.shape[0])
    t_obs = k * DT - 1e-3 * latency_ms  # observation before action k, delayed
    want = rotations.np_axis_angle(np.array([0.0, 0.0, 1.0]), rate * t_obs)
    np.testing.assert_allclose(rotations.np_geodesic_deg(out[k, 0], want), 0.0, atol=2e-3)


def test_filter_at_rest_without_bias_keeps_the_orientation_and_a_bias_drifts_yaw():
    k = 6
    r0 = rotations.np_axis_angle(np.array([1.0, 0.0, 0.0]), np.full(4, 0.3))
    ori = np.broadcast_to(r0, (k, S, 4, 3, 3))
    raw = np.zeros((k, S, 4, 6))
    raw[..., :3] = np.einsum("sji,j->si", r0, [0.0, 0.0, 9.81])  # R^T g_up
    still = ep.nominal_effects().replace(filter_on=jnp.ones(()))
    out = _sensed(still, r0, raw, ori)
    # float32 jitter of the normalised gradient step at the optimum: below 0.01 deg
    np.testing.assert_allclose(rotations.np_geodesic_deg(out, r0), 0.0, atol=1e-2)
    # a gyro bias along the sensor's vertical (unobservable yaw) integrates: b t
    up = r0[0].T @ np.array([0.0, 0.0, 1.0])
    bias = np.tile(np.radians(2.0) * up, (4, 1))
    biased = still.replace(gyro_bias=jnp.asarray(bias, jnp.float32))
    out = _sensed(biased, r0, raw, ori)
    t = np.arange(k) * DT
    np.testing.assert_allclose(rotations.np_geodesic_deg(out[:, 0], r0[0]), 2.0 * t, atol=0.02)


def test_actuator_latency_and_backlash():
    cmds = np.array([-1.0, 0.5, 0.5, -0.2, 1.0, 1.0])
    p = ep.resolve(parse_effects("actuator_latency=300"))  # 1.5 steps
    st = actuation.init_actuation(actuation.delay_length(DT))
    got = []
    for c in cmds:
        a, st = actuation.actuate(p, st, jnp.array([c, -c, 0.3, 0.4]), DT, jnp.asarray(0.05))
        got.append(np.asarray(a))
    got = np.array(got)
    # a 1.5-step delay: half of the command one step back, half of two steps back
    back1 = np.concatenate([[-1.0], cmds[:-1]])
    back2 = np.concatenate([[-1.0, -1.0], cmds[:-2]])
    np.testing.assert_allclose(got[:, 0], 0.5 * back1 + 0.5 * back2, atol=1e-6)
    np.testing.assert_allclose(got[:, 2:], [[0.3, 0.4]] * len(cmds))  # base untouched
    # backlash of 5 mm on a 50 mm servo: a band of 0.2 in command units, 0.1 either side
    p = ep.resolve(parse_effects("tendon_slack=5"))
    st = actuation.init_actuation(actuation.delay_length(DT))
    eff = []
    for c in [-1.0, 0.0, 0.5, 0.45, 0.3, 0.35]:
        a, st = actuation.actuate(p, st, jnp.array([c, c, 0.0, 0.0]), DT, jnp.asarray(0.05))
        eff.append(float(a[0]))
    np.testing.assert_allclose(eff, [-1.0, -0.1, 0.4, 0.4, 0.4, 0.4], atol=1e-6)
    # zero magnitudes pass the command through exactly
    st = actuation.init_actuation(actuation.delay_length(DT))
    a, _ = actuation.actuate(ep.nominal_effects(), st, jnp.array([0.3, -0.7, 0.1, 0.2]), DT, 0.05)
    np.testing.assert_array_equal(np.asarray(a), np.float32([0.3, -0.7, 0.1, 0.2]))
