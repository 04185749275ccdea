"""The env contract: shapes, determinism, observations, auto-reset, vmap, NaN, blow-up."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxiil.agents.envs import INFO_KEYS
from jaxiil.arm.env import reset_key

from .helpers import batch_params, with_object

KEY = jax.random.PRNGKey(3)
PULL = jnp.array([1.0, -1.0, 0.5, -0.5])


def _frames(state, elements):
    q = np.asarray(state.rod.Q)[:, :, list(elements)]
    return np.transpose(q, (2, 1, 0))  # sensor -> world: Q^T


def test_same_key_same_episode_and_objects_clear_of_the_arm(arm):
    obs1, s1 = arm.reset(KEY, arm.params)
    obs2, s2 = arm.reset(KEY, arm.params)
    for a, b in zip(jax.tree.leaves((obs1, s1)), jax.tree.leaves((obs2, s2)), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    keys = jax.random.split(KEY, 16)
    _, states = arm.vreset(keys, batch_params(arm.params, 16))
    xy = np.asarray(states.obj.position[:, :2])
    assert len({tuple(np.round(p, 6)) for p in xy}) == 16  # different keys, different places
    lo, hi = np.asarray(arm.params.region_lo), np.asarray(arm.params.region_hi)
    assert np.all(xy >= lo) and np.all(xy <= hi)
    r_obj = np.asarray(states.body.parts.radius[:, 0])
    gap = np.linalg.norm(xy - np.asarray(arm.params.base_start[:2]), axis=1)
    assert np.all(gap >= r_obj + arm.cfg.arm.radius + arm.cfg.object.clearance - 1e-6)
    # standing on the ground: its bottom at z = 0
    np.testing.assert_allclose(
        np.asarray(states.obj.position[:, 2]),
        np.asarray(states.body.parts.half_length[:, 0]),
        rtol=1e-5,
    )


def test_the_env_reports_the_policy_rate_the_run_and_its_export_record(arm):
    """network.json's control_hz (and so the exported policy's header) is the env's own rate:
    it was 1 Hz, the learner's fallback, for every arm run before session 15."""
    from types import SimpleNamespace

    from jaxiil.agents.config import TrainConfig
    from jaxiil.agents.networks import Networks
    from jaxiil.agents.program import network_config

    assert arm.env.control_hz == arm.cfg.task.control_hz == 5.0
    cfg = TrainConfig()
    nets = Networks(arm.env.observation_size, arm.env.action_size, cfg.network)
    ctx = SimpleNamespace(cfg=cfg, nets=nets, env=arm.env, stage="iil")
    assert network_config(ctx)["control_hz"] == 5.0


def test_step_returns_the_contract(arm):
    obs, s = arm.reset(KEY, arm.params)
    assert obs.shape == (36,) and obs.dtype == jnp.float32
    assert arm.env.observation_size == 36 and arm.env.action_size == 4
    obs, s, r, term, trunc, info = arm.step(KEY, s, PULL, arm.params)
    for key in INFO_KEYS:
        assert key in info, key
    assert info["terminal_obs"].shape == (36,)
    assert info["phase"].dtype == jnp.int32 and info["nan_action"].dtype == jnp.int32
    for key in ("reward_exploration", "reward_grasp", "coverage"):
        assert info[key].dtype == jnp.float32 and info[key].shape == ()
    for key in ("success", "encounter", "blowup"):
        assert info[key].dtype == jnp.bool_
    assert r.dtype == jnp.float32 and term.dtype == jnp.bool_ and trunc.dtype == jnp.bool_
    w = arm.params.weights
    np.testing.assert_allclose(
        float(r),
        float(
            w.exploration_scale * info["reward_exploration"] + w.grasp_scale * info["reward_grasp"]
        ),
        rtol=1e-6,
    )


def test_observation_is_the_four_imu_frames_and_nothing_else(arm):
    obs, s = arm.reset(KEY, arm.params)
    for _ in range(2):
        obs, s, *_ = arm.step(KEY, s, PULL, arm.params)
    rot = np.asarray(obs).reshape(4, 3, 3)
    assert np.all(np.isfinite(rot))
    np.testing.assert_allclose(
        rot @ np.transpose(rot, (0, 2, 1)), np.broadcast_to(np.eye(3), (4, 3, 3)), atol=1e-5
    )
    np.testing.assert_allclose(np.linalg.det(rot), 1.0, atol=1e-5)
    np.testing.assert_allclose(rot, _frames(s, arm.env.imu_elements), atol=1e-7)
    # the tendon pull bent the arm: the tip sensor no longer hangs straight down
    assert rot[3][2, 2] > -0.999
    # base to tip: the bend grows along the arm
    tilts = [r[2, 2] for r in rot]
    assert tilts[0] < tilts[1] < tilts[2] < tilts[3]


def test_nothing_privileged_leaks_into_the_observation(arm):
    """Two episodes that differ only in the object (where, how heavy), never touched: equal obs."""
    far_a = with_object(arm.params, mass=0.05, at=(-0.14, -0.14))
    far_b = with_object(arm.params, mass=0.4, radius=0.05, at=(0.13, -0.12))
    obs_a, sa = arm.reset(KEY, far_a)
    obs_b, sb = arm.reset(jax.random.PRNGKey(99), far_b)
    np.testing.assert_array_equal(np.asarray(obs_a), np.asarray(obs_b))
    action = jnp.array([0.5, -1.0, 0.3, 0.3])
    for _ in range(2):
        obs_a, sa, _, _, _, ia = arm.step(KEY, sa, action, far_a)
        obs_b, sb, _, _, _, ib = arm.step(KEY, sb, action, far_b)
        assert not bool(ia["encounter"]) and not bool(ib["encounter"])
        np.testing.assert_array_equal(np.asarray(obs_a), np.asarray(obs_b))
    assert not np.allclose(np.asarray(ia["object_position"]), np.asarray(ib["object_position"]))


def test_nan_action_is_an_error_outside_jit(arm):
    _, s = arm.reset(KEY, arm.params)
    with pytest.raises(ValueError, match="non-finite"):
        arm.env.step(KEY, s, np.array([0.0, np.nan, 0.0, 0.0]), arm.params)
    with pytest.raises(ValueError, match="4 numbers"):
        arm.env.step(KEY, s, np.zeros(3), arm.params)


def test_vmapped_batch_equals_single_env_runs_and_nan_stays_in_its_env(arm):
    n = 3
    keys = jax.random.split(KEY, n)
    params = batch_params(arm.params, n)
    obs_b, s_b = arm.vreset(keys, params)
    actions = jnp.array([[1.0, -1.0, 1.0, 0.0], [-1.0, 1.0, 0.0, 1.0], [0.2, 0.4, -1.0, -1.0]])
    nan_actions = actions.at[1, 0].set(jnp.nan).at[1, 3].set(jnp.inf)
    s_nan = s_b
    for _ in range(2):
        obs_b, s_b, r_b, _, _, info_b = arm.vstep(keys, s_b, actions, params)
        obs_n, s_nan, r_n, _, _, info_n = arm.vstep(keys, s_nan, nan_actions, params)
    np.testing.assert_array_equal(np.asarray(info_n["nan_action"]), [0, 2, 0])
    np.testing.assert_array_equal(np.asarray(info_b["nan_action"]), [0, 0, 0])
    for i in (0, 2):
        np.testing.assert_array_equal(np.asarray(obs_n[i]), np.asarray(obs_b[i]))
        np.testing.assert_array_equal(np.asarray(s_nan.rod.x[i]), np.asarray(s_b.rod.x[i]))
    assert np.all(np.isfinite(np.asarray(obs_n))) and np.all(np.isfinite(np.asarray(s_nan.rod.x)))
    for i in range(n):
        obs, s = arm.reset(keys[i], arm.params)
        zeroed = jnp.where(jnp.isfinite(nan_actions[i]), nan_actions[i], 0.0)
        s_z = s
        for _ in range(2):
            obs, s, r, _, _, info = arm.step(keys[i], s, actions[i], arm.params)
            obs_z, s_z, *_ = arm.step(keys[i], s_z, zeroed, arm.params)
        # vectorised and scalar float32 kernels round differently, and 4000 substeps of a
        # twisting arm amplify that to ~3e-5; a wrong batch axis would differ by O(0.1)
        np.testing.assert_allclose(np.asarray(obs), np.asarray(obs_b[i]), atol=2e-4)
        np.testing.assert_allclose(np.asarray(s.rod.x), np.asarray(s_b.rod.x[i]), atol=2e-5)
        np.testing.assert_allclose(float(r), float(r_b[i]), rtol=1e-3, atol=1e-4)
        np.testing.assert_allclose(np.asarray(obs_z), np.asarray(obs_n[i]), atol=2e-4)


def test_episode_ends_with_the_lift_and_auto_resets(arm):
    key = jax.random.PRNGKey(5)
    obs0, s = arm.reset(key, arm.params)
    steps = arm.cfg.task.episode_steps
    base_z = []
    for k in range(steps):
        obs, s, r, term, trunc, info = arm.step(
            key, s, jnp.array([0.0, -1.0, 0.0, 0.0]), arm.params
        )
        base_z.append(float(info["base_position"][2]))
        assert bool(term) == (k == steps - 1) and not bool(trunc)
        assert bool(info["lift_phase"]) == (k >= arm.cfg.task.task_steps)
    # the base rose by the lift height during the lift test
    assert base_z[arm.cfg.task.task_steps - 1] == pytest.approx(arm.cfg.arm.base_height, abs=1e-4)
    assert base_z[-1] - base_z[0] == pytest.approx(arm.cfg.task.lift_height, rel=0.03)
    assert not bool(info["success"])  # nothing was grasped
    reset_obs, reset_state = arm.reset(reset_key(key), arm.params)
    np.testing.assert_array_equal(np.asarray(obs), np.asarray(reset_obs))
    assert int(s.step) == 0
    np.testing.assert_array_equal(np.asarray(s.obj.position), np.asarray(reset_state.obj.position))
    # the pulled tendon kept the arm bent to the end; the new episode starts hanging straight
    assert not np.allclose(np.asarray(info["terminal_obs"]), np.asarray(obs), atol=1e-2)


def test_a_blown_up_env_is_marked_reset_and_not_passed_on(arm):
    _, s = arm.reset(KEY, arm.params)
    wild = s.replace(rod=s.rod.replace(v=s.rod.v.at[:, -1].set(jnp.array([500.0, 0.0, 0.0]))))
    obs, s2, r, term, trunc, info = arm.step(KEY, wild, PULL, arm.params)
    assert bool(info["blowup"]) and bool(trunc) and not bool(term)
    assert float(r) == 0.0 and float(info["reward_exploration"]) == 0.0
    assert float(info["reward_grasp"]) == 0.0
    assert int(s2.step) == 0 and not bool(s2.rod.blown_up)
    reset_obs, reset_state = arm.reset(reset_key(KEY), arm.params)
    np.testing.assert_array_equal(np.asarray(s2.obj.position), np.asarray(reset_state.obj.position))
    np.testing.assert_array_equal(np.asarray(obs), np.asarray(reset_obs))
    assert np.all(np.isfinite(np.asarray(info["terminal_obs"])))
    # the critics' privileged view of the blown-up step is finite too (its object is not)
    assert not np.all(np.isfinite(np.asarray(info["object_position"])))
    assert np.all(np.isfinite(np.asarray(info["privileged"])))
    assert np.all(np.isfinite(np.asarray(info["next_privileged"])))
    # a healthy step is not marked
    _, _, _, _, _, ok = arm.step(KEY, s, PULL, arm.params)
    assert not bool(ok["blowup"])


def test_ranges_are_drawn_per_env_within_bounds(arm):
    ranges = arm.params.ranges.replace(
        object_mass=jnp.array([0.05, 0.2]), youngs_modulus=jnp.array([0.8e6, 1.2e6])
    )
    params = arm.params.replace(ranges=ranges)
    _, states = arm.vreset(jax.random.split(KEY, 16), batch_params(params, 16))
    mass = np.asarray(states.body.mass)
    e = np.asarray(states.drawn.youngs_modulus)
    assert np.all((mass >= 0.05) & (mass <= 0.2)) and np.ptp(mass) > 0.02
    assert np.all((e >= 0.8e6) & (e <= 1.2e6)) and np.ptp(e) > 0.05e6


def test_base_tracks_the_commanded_target(arm):
    _, s = arm.reset(KEY, arm.params)
    for _ in range(2):
        _, s, *_ = arm.step(KEY, s, jnp.array([-1.0, -1.0, 1.0, -1.0]), arm.params)
    target = np.asarray(s.base.target)
    step = arm.cfg.base.speed * arm.cfg.task.control_dt
    np.testing.assert_allclose(target[:2], [2 * step, -2 * step], rtol=1e-5)
    for _ in range(3):  # 0.6 s, past the PID's 0.4 s settling time
        _, s, *_ = arm.step(KEY, s, jnp.array([-1.0, -1.0, 0.0, 0.0]), arm.params)
    np.testing.assert_allclose(np.asarray(s.base.position), target, atol=0.02 * 2 * step)


def test_stepping_and_auto_reset_do_not_recompile(arm):
    """The state step returns (also after an auto-reset) has the types step was traced with."""
    key = jax.random.PRNGKey(8)
    _, s = arm.reset(key, arm.params)
    _, s, *_ = arm.step(key, s, PULL, arm.params)
    before = arm.step._cache_size()
    for _ in range(arm.cfg.task.episode_steps + 1):  # through the end of the episode
        _, s, *_ = arm.step(key, s, PULL, arm.params)
    assert arm.step._cache_size() == before


def test_the_crossed_helical_tendons_curl_the_arm_clockwise_and_counter_clockwise(arm):
    """Seen from above, pulling tendon 1 turns the arm clockwise along its length, tendon 2
    counter-clockwise, as mirror images (the helices are mirrored through the d2-d3 plane)."""
    params = with_object(arm.params, at=(0.14, 0.14))
    tips, sweeps = [], []
    for tendon in (0, 1):
        _, s = arm.reset(KEY, params)
        action = jnp.array([-1.0, -1.0, 0.0, 0.0]).at[tendon].set(1.0)
        for _ in range(10):
            _, s, *_ = arm.step(KEY, s, action, params)
        x = np.asarray(s.rod.x) - np.asarray(params.base_start)[:, None]
        angle = np.unwrap(np.arctan2(x[1, 2:], x[0, 2:]))  # node 1 sits on the axis
        turn = np.diff(angle)
        sweeps.append(angle[-1] - angle[0])
        assert np.all(np.sign(turn) == np.sign(sweeps[-1]))  # one way all along the arm
        tips.append(x[:, -1])
    assert np.degrees(sweeps[0]) < -60.0 and np.degrees(sweeps[1]) > 60.0
    np.testing.assert_allclose(tips[1], tips[0] * np.array([-1.0, 1.0, 1.0]), atol=2e-3)


def test_the_critics_privileged_state_is_the_true_state_before_and_after_each_step(arm):
    """info["privileged"] is the state the step starts from, info["next_privileged"] the state
    it ends in (before an auto-reset): the object relative to the base, the base, the time."""
    from jaxiil.arm.privileged import PRIVILEGED_SIZE

    assert arm.env.privileged_size == PRIVILEGED_SIZE
    key = jax.random.PRNGKey(11)
    _, s = arm.reset(key, arm.params)
    rel0 = (np.asarray(s.obj.position) - np.asarray(s.base.position))[:2] / 0.1
    steps = arm.cfg.task.episode_steps
    before, after = [], []
    for _ in range(steps + 1):  # one step into the next episode
        _, s, _, _, _, info = arm.step(key, s, PULL, arm.params)
        before.append(np.asarray(info["privileged"]))
        after.append(np.asarray(info["next_privileged"]))
        # after the step: the object and base the info reports, in 10 cm
        rel = (np.asarray(info["object_position"]) - np.asarray(info["base_position"]))[:2]
        np.testing.assert_allclose(after[-1][:2], rel / 0.1, atol=1e-5)
        np.testing.assert_allclose(after[-1][2:4], np.asarray(info["base_position"])[:2] / 0.1)
        assert after[-1][7] == pytest.approx(int(info["episode_step"]) / steps)
    np.testing.assert_allclose(before[0][:2], rel0, atol=1e-6)
    assert before[0][7] == 0.0 and before[0][5] == 0.0  # first step: time 0, not touched
    for k in range(steps - 1):  # within the episode one step's end is the next one's start
        np.testing.assert_array_equal(before[k + 1], after[k])
    assert after[steps - 1][7] == 1.0  # the last step ends the episode ...
    assert before[steps][7] == 0.0  # ... and the next one starts a fresh episode
