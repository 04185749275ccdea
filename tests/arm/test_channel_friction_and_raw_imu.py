"""Tendon friction in the channel (capstan law, hysteresis) and the IMU chips' raw readings.

These two env features exist for the reality model (jaxiil/reality): a real tendon rubs in its
channel, and a real IMU reports specific force and angular rate, not a rotation matrix.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxiil.arm import config as arm_config
from jaxiil.arm import env as arm_env
from jaxiil.arm import tendons
from tests.arm.helpers import batch_params


def _arc_tendon(n: int, sweep: float, radius: float = 0.1):
    """A tendon lying on a circular arc: anchor at angle 0, n points up to angle `sweep`."""
    phi = sweep * np.arange(n + 1) / n
    chain = radius * np.stack([np.cos(phi), np.sin(phi), np.zeros_like(phi)])
    chain = jnp.asarray(chain)
    return chain[:, 0], chain[:, 1:]


@pytest.mark.parametrize("mu", [0.0, 0.2, 0.5])
def test_capstan_law_on_an_arc_and_the_forces_balance_the_spool(mu):
    jax.config.update("jax_enable_x64", True)
    try:
        sweep, tension, n = math.pi, 3.0, 400
        anchor, points = _arc_tendon(n, sweep)
        forces, _ = tendons.tendon_loads(points, anchor, jnp.zeros_like(points), tension, mu)
        # the tendon leaves the last point with the tension the capstan law leaves it
        # (Euler-Eytelwein): T exp(-mu * total turning), the turning of an arc being its sweep;
        # the n chords turn by sweep (n - 1) / n only, an O(mu sweep / n) discretisation error
        tip = float(jnp.linalg.norm(forces[:, -1]))
        truth = tension * math.exp(-mu * sweep)
        assert abs(tip / truth - 1.0) <= 1.2 * mu * sweep / n + 1e-9
        # the tendon is massless: everything it puts on the arm sums to minus its pull at the
        # spool, T along the first segment, whatever the friction in between
        u0 = (points[:, 0] - anchor) / jnp.linalg.norm(points[:, 0] - anchor)
        np.testing.assert_allclose(np.asarray(forces.sum(axis=1)), -tension * u0, atol=1e-9)
    finally:
        jax.config.update("jax_enable_x64", False)


def test_friction_direction_reverses_after_its_travel_and_saturates():
    length = 5e-4
    sigma = tendons.friction_direction(jnp.zeros(2), jnp.array([0.25 * length, -length]), length)
    np.testing.assert_allclose(sigma, [0.25, -1.0], rtol=1e-6)
    # from sliding in (+1), paying out one length only halts it; two reverse it
    s1 = tendons.friction_direction(jnp.ones(()), -length, length)
    s2 = tendons.friction_direction(s1, -length, length)
    assert float(s1) == pytest.approx(0.0, abs=1e-6)
    assert float(s2) == pytest.approx(-1.0)
    assert float(tendons.friction_direction(jnp.ones(()), 3 * length, length)) == 1.0


@pytest.fixture(scope="module")
def raw_env():
    cfg = arm_config.from_dict(
        {
            "arm": {"n_elem": 10},
            "task": {"dt": 2e-4, "task_time": 4.0, "samples_per_step": 4, "settle_time": 1.0},
            "sensors": {"raw": True},
        }
    )
    env = arm_env.make_env(cfg)
    vstep = jax.jit(jax.vmap(env.step))
    vreset = jax.jit(jax.vmap(env.reset))
    return env, vreset, vstep


def test_imu_chips_at_rest_read_gravity_and_no_rate(raw_env):
    env, vreset, vstep = raw_env
    params = batch_params(env.default_params, 1)
    keys = jax.random.split(jax.random.key(0), 1)
    obs, state = vreset(keys, params)
    # tendons released, base still: the arm stays hanging at rest
    action = jnp.array([[-1.0, -1.0, 0.0, 0.0]])
    obs, state, _, _, _, info = vstep(keys, state, action, params)
    samples = env.config.task.samples_per_step
    assert info["imu_raw"].shape == (1, samples, 4, 6)
    assert info["imu_orientations"].shape == (1, samples, 4, 3, 3)
    np.testing.assert_allclose(
        info["imu_t"][0], np.arange(1, samples + 1) / samples * env.config.task.control_dt, 1e-6
    )
    rot = np.asarray(info["imu_orientations"][0])  # (S, 4, 3, 3), sensor -> world
    raw = np.asarray(info["imu_raw"][0])
    # at rest an accelerometer reads -g: 9.81 m/s^2 "up", expressed in the sensor frame
    up = np.einsum("skji,j->ski", rot, np.array([0.0, 0.0, 9.81]))
    np.testing.assert_allclose(raw[..., :3], up, atol=0.05)
    np.testing.assert_allclose(raw[..., 3:], 0.0, atol=0.02)
    # the last sample is the step's observation
    np.testing.assert_allclose(rot[-1].reshape(-1), np.asarray(obs[0]), atol=1e-6)


def test_channel_friction_lessens_the_pull_and_holds_the_bend_on_release(raw_env):
    env, vreset, vstep = raw_env
    base = env.default_params
    frictions = jnp.array([0.0, 0.4])
    params = batch_params(base, 2)
    params = params.replace(tendon_friction=jnp.stack([frictions, frictions], axis=1))
    keys = jax.random.split(jax.random.key(1), 2)
    _, state = vreset(keys, params)

    def distal_share(state):
        """Turning of the distal half of the centreline over that of the proximal half."""
        d3 = np.asarray(state.rod.Q[:, 2])  # (B, 3, n): the tangents
        cos = np.sum(d3[:, :, 1:] * d3[:, :, :-1], axis=1)
        angle = np.arccos(np.clip(cos, -1.0, 1.0))  # between successive tangents
        half = angle.shape[1] // 2
        return angle[:, half:].sum(axis=1) / angle[:, :half].sum(axis=1), angle.sum(axis=1)

    def run(state, command, steps):
        action = jnp.tile(jnp.array([command, -1.0, 0.0, 0.0]), (2, 1))
        for _ in range(steps):
            _, state, _, _, _, _ = vstep(keys, state, action, params)
        return state, distal_share(state)

    state, (pulled, bend) = run(state, 1.0, 6)  # reel in the whole travel (1 s at the speed limit)
    assert np.all(bend > 1.0)  # rad: both arms curl
    # sliding in, the hold is the servo end's tension
    np.testing.assert_allclose(state.channel.hold[:, 0], state.tension[:, 0], rtol=1e-6)
    pulled_tension = np.asarray(state.tension[:, 0])
    # the stiff tendon fixes the path's length, so friction moves the curl rather than removing
    # it: reeling in, it takes tension off the distal arm, which bends less, the proximal more
    assert pulled[1] < 0.9 * pulled[0]
    state, (released, _) = run(state, 0.0, 6)  # pay half of the travel out
    np.testing.assert_allclose(np.asarray(state.spool[:, 0]), 0.5 * env.config.tendons.max_pull)
    # paying out reverses it: friction now holds tension in the distal arm, which stays bent
    # more than the frictionless arm's at the same spool position (the hysteresis loop)
    assert released[1] > 1.3 * released[0]
    assert float(state.channel.sigma[1, 0, 0]) == -1.0  # the servo end pays out
    assert np.all(np.abs(np.asarray(state.channel.sigma[1])) <= 1.0)
    # paying out, the hold keeps the tension the servo had when it stopped sliding in, which
    # is larger than the servo end's now
    hold = np.asarray(state.channel.hold[:, 0])
    assert np.all(hold >= pulled_tension * (1 - 1e-6))
    assert np.all(hold > 1.5 * np.asarray(state.tension[:, 0]))


def test_the_hold_restarts_when_sliding_in_and_keeps_the_largest_tension_otherwise():
    hold, tension = jnp.array([5.0, 5.0, 2.0]), jnp.array([3.0, 3.0, 3.0])
    sigma = jnp.array([1.0, 0.5, -1.0])
    # sliding in: the servo end carries the most, the hold is T; otherwise the larger of the two
    np.testing.assert_allclose(tendons.holding_tension(hold, sigma, tension), [3.0, 5.0, 3.0])
    np.testing.assert_allclose(tendons.holding_tension(hold, sigma), [0.0, 5.0, 2.0])


def _channel(rod_state, args, spool, sigma, hold, rest_length, stiffness):
    """A channel in which nothing slides this substep: per-tendon directions, given holds."""
    slide = tendons.slide_positions(rod_state, *args, spool, rest_length, stiffness)
    sigma = jnp.broadcast_to(jnp.asarray(sigma, slide.dtype)[:, None], slide.shape)
    return tendons.ChannelState(sigma=sigma, slide=slide, hold=jnp.asarray(hold, slide.dtype))


def _curled(raw_env, key=4):
    """One env's arm curled by the first tendon (frictionless), and what `drive` needs."""
    env, vreset, vstep = raw_env
    params = batch_params(env.default_params, 1)
    keys = jax.random.split(jax.random.key(key), 1)
    _, state = vreset(keys, params)
    straight = jax.tree.map(lambda a: a[0], state.rod)
    for _ in range(6):
        _, state, *_ = vstep(keys, state, jnp.array([[1.0, -1.0, 0.0, 0.0]]), params)
    p = env.default_params
    args = (p.tendon_offsets, p.tendon_anchors, state.base.position[0], p.base_directors)
    stiffness = jnp.array([float(state.drawn.tendon_stiffness[0]), 0.0])  # the second: no load
    return p, jax.tree.map(lambda a: a[0], state.rod), straight, args, state.spool[0], stiffness


def test_paying_out_the_tip_carries_no_more_than_the_hold(raw_env):
    """The capstan law's paying-out branch, bounded by the tendon's hold, on a curled arm."""
    p, rod_state, _, args, spool, stiffness = _curled(raw_env)
    pts = tendons.tendon_points(rod_state, p.tendon_offsets[0])
    chain = jnp.concatenate([tendons.anchor_point(*args[2:], p.tendon_anchors[0])[:, None], pts], 1)
    seg = chain[:, 1:] - chain[:, :-1]
    u = seg / jnp.linalg.norm(seg, axis=0)
    wrap = float(tendons.turning_angles(u)[-1])
    mu = 0.5
    assert math.exp(mu * wrap) > 1.5  # curled enough for the bound to matter

    def tip(sigma, hold):
        friction = tendons.Friction(
            mu=jnp.array([mu, 0.0]), length=jnp.asarray(5e-4),
            channel=_channel(
                rod_state, args, spool, [sigma, 0.0], [hold, 0.0], p.tendon_rest_length, stiffness
            ),
        )  # fmt: skip
        t, f, _, channel = tendons.drive(
            rod_state, *args, p.tendon_rest_length, spool, stiffness, friction
        )
        # the massless tendon: its loads sum to minus its pull at the spool, T along u_0
        np.testing.assert_allclose(f.sum(axis=1), -t[0] * u[:, 0], atol=1e-5 * float(t[0]))
        # nothing slid: the directions are kept
        np.testing.assert_allclose(channel.sigma[0], sigma, atol=1e-3)
        # the tip element has nothing leaving it: its force is the last segment's tension
        return float(t[0]), float(jnp.linalg.norm(f[:, -1])), float(channel.hold[0])

    t_servo, bare, _ = tip(-1.0, 1e9)  # a hold beyond reach: the bare capstan law
    assert bare == pytest.approx(t_servo * math.exp(mu * wrap), rel=1e-4)  # Euler-Eytelwein
    _, held, hold = tip(-1.0, 0.0)  # nothing held before: the hold is T, as frictionless
    assert held == pytest.approx(t_servo, rel=1e-4) and hold == pytest.approx(t_servo, rel=1e-6)
    assert tip(-1.0, 1.2 * t_servo)[1] == pytest.approx(1.2 * t_servo, rel=1e-4)
    # reeling in, the hold restarts from T and never binds: the tip keeps exp(-mu wrap) of T
    _, reeled, hold = tip(1.0, 1e9)
    assert reeled == pytest.approx(t_servo * math.exp(-mu * wrap), rel=1e-4)
    assert hold == pytest.approx(t_servo, rel=1e-6)


def test_the_sliding_direction_follows_the_arm_not_only_the_spool(raw_env):
    """With the spool still, an arm that changes shape still slides its tendon in the channel."""
    p, curled, straight, args, spool, stiffness = _curled(raw_env)
    # the channel as it was on the straight arm, the spool where it is now: no direction yet
    at_rest = _channel(
        straight, args, spool, [0.0, 0.0], [0.0, 0.0], p.tendon_rest_length, stiffness
    )
    friction = tendons.Friction(mu=jnp.array([0.3, 0.3]), length=jnp.asarray(5e-4), channel=at_rest)
    _, _, _, channel = tendons.drive(
        curled, *args, p.tendon_rest_length, spool, stiffness, friction
    )
    shift = np.asarray(channel.slide - at_rest.slide)  # (2, n): the sliding at each segment
    sigma = np.asarray(channel.sigma)
    # the spool did not move: the servo end did not slide, and keeps its (no) direction
    np.testing.assert_allclose(shift[:, 0], 0.0, atol=1e-6)
    np.testing.assert_allclose(sigma[:, 0], 0.0, atol=2e-3)
    # the pulled tendon, taut and anchored at both ends, slid along the arm by more than the
    # pre-sliding length: a direction the spool-only state could not have had
    assert np.max(np.abs(shift[0])) > 2 * 5e-4

    # the slack tendon's material moves with the servo end: the path's change before each point
    # (the Dahl law below then turns the sliding into directions)
    def before(rod):
        return tendons.slide_positions(rod, *args, spool, p.tendon_rest_length, stiffness)

    np.testing.assert_allclose(shift[1], (before(curled) - before(straight))[1], atol=1e-6)
    # every direction moved by its own sliding over the pre-sliding length, saturating at +-1
    np.testing.assert_allclose(sigma, np.clip(shift / 5e-4, -1.0, 1.0), atol=2e-3)


def test_both_tendons_at_once_equal_the_separate_functions(raw_env):
    """`tendons.drive` (the env's fused path) against the separately tested functions."""
    env, vreset, _ = raw_env
    p = env.default_params
    _, state = jax.jit(env.reset)(jax.random.key(3), p)
    rod_state = state.rod.replace(x=state.rod.x.at[0].add(0.01 * state.rod.x[2]))  # bent a bit
    spool = jnp.array([0.03, 0.01])
    sigma = jnp.array([1.0, -1.0])  # one reeling in, one paying out
    mu = jnp.array([0.3, 0.2])
    args = (p.tendon_offsets, p.tendon_anchors, p.base_start, p.base_directors)
    lengths = tendons.path_lengths(rod_state, *args)
    tension = tendons.tension(lengths, p.tendon_rest_length, spool, 1e4)
    f, t = tendons.all_tendon_loads(rod_state, *args, tension, mu * sigma)
    # uniform directions, no bound
    still = _channel(rod_state, args, spool, sigma, [1e9, 1e9], p.tendon_rest_length, 1e4)
    friction = tendons.Friction(mu=mu, length=jnp.asarray(5e-4), channel=still)
    t2, f2, tq2, _ = tendons.drive(rod_state, *args, p.tendon_rest_length, spool, 1e4, friction)
    assert float(jnp.min(tension)) > 0.0  # both taut: the loads are not trivially zero
    np.testing.assert_allclose(t2, tension, rtol=1e-5)
    np.testing.assert_allclose(f2, f, atol=1e-5 * float(jnp.max(jnp.abs(f))))
    np.testing.assert_allclose(tq2, t, atol=1e-5 * float(jnp.max(jnp.abs(t))))


def test_a_stalled_servo_holds_its_stall_tension_and_no_more(raw_env):
    """`tendons.stall_tension`: a pull beyond the servo's torque leaves the tendon at T_stall."""
    env, vreset, vstep = raw_env
    params = batch_params(env.default_params, 2)
    stall = jnp.array([jnp.inf, 10.0])  # N: the second servo is weak
    params = params.replace(tendon_stall_tension=stall)
    keys = jax.random.split(jax.random.key(5), 2)
    _, state = vreset(keys, params)
    peak = np.zeros(2)
    for _ in range(6):  # reel the first tendon in fully
        _, state, *_ = vstep(
            keys, state, jnp.tile(jnp.array([1.0, -1.0, 0.0, 0.0]), (2, 1)), params
        )
        peak = np.maximum(peak, np.asarray(state.tension[:, 0]))
    assert peak[0] > 2.0 * 10.0  # unlimited, the full pull carries far more than the weak servo
    assert peak[1] == pytest.approx(10.0, rel=1e-5)  # the weak one stalls there
    # stalled, it pulls less and the arm curls less (the turning of its centreline)
    d3 = np.asarray(state.rod.Q[:, 2])
    bend = np.arccos(np.clip(np.sum(d3[:, :, 1:] * d3[:, :, :-1], axis=1), -1, 1)).sum(axis=1)
    assert bend[1] < 0.8 * bend[0]


def test_a_negative_stall_tension_is_refused():
    with pytest.raises(Exception, match="tendons.stall_tension"):
        arm_config.from_dict({"tendons": {"stall_tension": -1.0}})
