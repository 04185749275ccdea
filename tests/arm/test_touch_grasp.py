"""The blind two-touch grasp (jaxiil.arm.touch_grasp): its phases, its blindness, and its lifts.

The phase logic is checked as the pure function it is. That the teacher is blind is checked by
moving the object and asking whether anything it does changes. Whether it grasps is left to
the env's own lift test on the 20 s task (the physics decides; the teacher only acts), with an
object out of reach as the control.
"""

from __future__ import annotations

from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxiil.arm import touch_grasp as tg
from jaxiil.arm.register import blind_grasp
from jaxiil.errors import InputError

CONFIGS = Path(__file__).resolve().parents[2] / "experiments" / "configs"
LONG = CONFIGS / "arm_graspable_20s.yaml"
PLAN = tg.TouchGrasp(reposition_steps=5, raise_steps=3, sweep_steps=4, curl_steps=6)


def memory(mode, since):
    blank = tg.TouchMemory.empty()
    return blank.replace(mode=jnp.asarray(mode, jnp.int32), since=jnp.asarray(since, jnp.int32))


def mode_after(mode, since, touched=True, touching=False, arrived=False, steps_left=50):
    m = tg.next_mode(PLAN, memory(mode, since), touched, touching, arrived, steps_left)
    return int(m)


def test_the_phases_follow_the_touches_and_the_clock():
    assert mode_after(tg.SEARCH, 9, touched=False) == tg.SEARCH
    assert mode_after(tg.SEARCH, 9) == tg.REPOSITION  # the first touch
    assert mode_after(tg.REPOSITION, 1) == tg.REPOSITION
    assert mode_after(tg.REPOSITION, 1, arrived=True) == tg.RAISE
    assert mode_after(tg.REPOSITION, 5) == tg.RAISE  # never there: it gives up going round
    assert mode_after(tg.RAISE, 2, touching=True) == tg.RAISE  # the raise takes its steps
    assert mode_after(tg.RAISE, 3) == tg.SWEEP
    # the first sweep step still feels the raise; a touch after it is the second touch
    assert mode_after(tg.SWEEP, 0, touching=True) == tg.SWEEP
    assert mode_after(tg.SWEEP, 1, touching=True) == tg.CURL
    assert mode_after(tg.SWEEP, 4) == tg.CURL  # swept past without a touch: curl anyway
    assert mode_after(tg.CURL, 30, touching=False) == tg.CURL  # held to the end


def test_a_late_touch_curls_in_time_for_the_lift():
    for mode in (tg.REPOSITION, tg.RAISE, tg.SWEEP):
        assert mode_after(mode, 0, steps_left=PLAN.curl_steps + 1) == tg.CURL
        assert mode_after(mode, 0, steps_left=PLAN.curl_steps + 2) == mode
    assert mode_after(tg.SEARCH, 0, touched=False, steps_left=1) == tg.SEARCH  # no touch, nothing


def test_each_phase_moves_what_it_says():
    e, f = np.asarray(PLAN.elbow_dir), np.asarray(PLAN.curl_dir)
    estimate, target = jnp.array([0.05, 0.02]), jnp.array([-0.1, 0.1])
    step = 0.02

    def act(mode, since=0):
        return np.asarray(tg.act(PLAN, step, mode, since, estimate, target))

    start = np.asarray(estimate) - PLAN.root * e - PLAN.behind * f
    a = act(tg.REPOSITION)
    np.testing.assert_array_equal(a[:2], [-1.0, -1.0])  # tendons released: the arm hangs
    heading = (start - np.asarray(target)) / np.linalg.norm(start - np.asarray(target))
    assert np.dot(a[2:], heading) > 0.9 * np.linalg.norm(a[2:]) > 0  # towards the sweep start
    a = act(tg.RAISE)
    np.testing.assert_allclose(a, [PLAN.elbow, -1.0, 0.0, 0.0], atol=1e-7)
    a = act(tg.SWEEP)
    np.testing.assert_allclose(a[2:], PLAN.sweep_speed * f, atol=1e-7)  # along +f
    first, last = act(tg.CURL, 0), act(tg.CURL, PLAN.curl_steps - 1)
    np.testing.assert_array_equal(first[2:], [0.0, 0.0])  # the base stays while it curls
    assert first[1] < last[1]
    np.testing.assert_allclose(last[:2], [PLAN.elbow_final, PLAN.curl], atol=1e-6)


@pytest.fixture(scope="module")
def long_env():
    return blind_grasp(config=str(LONG))


@pytest.mark.parametrize("variant", sorted(tg.VARIANTS))
def test_the_teacher_never_reads_the_object(long_env, variant):
    """Two states that differ only in where the object is give the same actions and memory
    at every step of a touch's aftermath: the teacher is blind."""
    env = long_env
    teach = jax.jit(tg.touch_teacher(env, **tg.VARIANTS[variant]))
    _, state = env.reset(jax.random.PRNGKey(3), env.default_params)
    moved = state.replace(obj=state.obj.replace(position=state.obj.position + 0.07))
    touched = lambda s, k: s.replace(  # noqa: E731
        step=jnp.asarray(k, jnp.int32),
        encounter=jnp.asarray(True),
        contact_prev=s.contact_prev.at[3].set(k % 3 == 0),
    )
    m_a = m_b = tg.TouchMemory.empty()
    prev = jnp.array([-1.0, -1.0, 0.8, -0.6])
    modes = set()
    for k in range(20, 45):
        a, act_a, m_a = teach(touched(state, k), m_a, prev, jnp.asarray(False))
        b, act_b, m_b = teach(touched(moved, k), m_b, prev, jnp.asarray(False))
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
        assert bool(act_a) and bool(act_b)
        for x, y in zip(jax.tree.leaves(m_a), jax.tree.leaves(m_b), strict=True):
            np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
        modes.add(int(m_a.mode))
        prev = a
    assert modes >= {tg.REPOSITION, tg.RAISE, tg.SWEEP, tg.CURL}  # every phase was run
    if variant == "finger_touch":
        # the estimate came from the base and the touching command, 2.5 cm ahead of the base
        want = np.asarray(state.base.target[:2]) + tg.TouchGrasp.ahead * np.array([0.8, -0.6])
        np.testing.assert_allclose(np.asarray(m_a.estimate), want, atol=1e-6)
    # a new episode forgets it all
    _, active, fresh = teach(state, m_a, prev, jnp.asarray(True))
    assert not bool(active) and int(fresh.mode) == tg.SEARCH


def _arc_observation(kappa, fractions, length):
    """IMU rotations on an arm bent into a circular arc of curvature kappa in the x-z plane,
    hanging from the base: the tangent d3(s) = (sin ks, 0, -cos ks)."""
    rows = []
    for fr in fractions:
        a = kappa * fr * length
        d3 = np.array([np.sin(a), 0.0, -np.cos(a)])
        d2 = np.array([0.0, 1.0, 0.0])
        d1 = np.cross(d2, d3)
        rows.append(np.stack([d1, d2, d3], axis=1))  # R's columns: the directors in the world
    return jnp.asarray(np.stack(rows).reshape(-1), jnp.float32)


@pytest.mark.parametrize("kappa", [0.0, 2.0, 5.0])
def test_the_arms_shape_from_its_imus_matches_a_bent_arc(kappa):
    """The IMUs' tangents, integrated along the arm, place each IMU where an arc of that
    curvature has it: x(s) = (1 - cos ks) / k (the trapezoid rule's error, < 3 mm here)."""
    fractions, length = (0.2, 0.45, 0.7, 0.95), 0.3
    got = np.asarray(tg.arm_offsets(_arc_observation(kappa, fractions, length), fractions, length))
    s = np.asarray(fractions) * length
    x = s * 0 if kappa == 0 else (1 - np.cos(kappa * s)) / kappa
    np.testing.assert_allclose(got[0], [0.0, 0.0])
    np.testing.assert_allclose(got[1:, 0], x, atol=3e-3)
    np.testing.assert_allclose(got[1:, 1], 0.0, atol=1e-7)
    if kappa > 0:  # a bend is seen: the tip is well away from the base
        assert got[-1, 0] > 0.05


def test_the_arm_estimate_lies_beyond_the_touching_part_along_its_motion():
    fractions = (0.2, 0.45, 0.7, 0.95)
    arm = jnp.array([[0.0, 0.0], [0.0, 0.0], [0.02, 0.0], [0.04, 0.0], [0.06, 0.0]])
    place = np.asarray(tg.point_on_arm(arm, fractions, 0.575))  # halfway from 0.45 to 0.7
    np.testing.assert_allclose(place, [0.03, 0.0], atol=1e-7)
    plan = tg.TouchGrasp()
    got = tg.first_touch_estimate(plan, None, None, (jnp.asarray(place), jnp.array([0.0, -0.01])))
    np.testing.assert_allclose(np.asarray(got), [0.03, -plan.arm_ahead], atol=1e-5)


def test_the_two_touch_grasp_refuses_a_task_too_short():
    env = blind_grasp(config=str(CONFIGS / "arm_graspable.yaml"), task={"task_time": 1.6})
    with pytest.raises(InputError, match="task_time"):
        tg.touch_teacher(env)


B_REACH, B_FAR = 12, 2
SEARCH_SPEED = 0.5  # base command of the search: a touch at half speed (full speed pushes harder)


@pytest.mark.slow
def test_after_a_straight_search_the_two_touch_grasp_lifts_many_objects(long_env):
    """The search heads straight at each object (the one privileged part, standing in for
    whatever search found it); from the first touch on, the blind teacher acts. The env's lift
    test decides. The floor: the one-touch blind teacher lifted about 35 % of the objects a
    raster search touched early, the privileged contact teacher about 65 %
    (experiments/scripts/teacher_probe.py); 16 placements of this search gave 9. An object
    beyond the workspace is never touched and never lifted."""
    env = long_env
    params, cfg = env.default_params, env.config
    b = B_REACH + B_FAR
    keys = jax.random.split(jax.random.PRNGKey(2026), b)
    _, states = jax.vmap(env.reset, in_axes=(0, None))(keys, params)
    placed = np.asarray(states.obj.position[:, :2]).copy()
    placed[B_REACH:] = (-0.45, 0.0)  # beyond the base's reach
    states = states.replace(
        obj=states.obj.replace(
            position=states.obj.position.at[:, :2].set(jnp.asarray(placed, jnp.float32))
        )
    )
    teach = jax.vmap(tg.touch_teacher(env))

    @jax.jit
    def step(s, memory, prev):
        to = s.obj.position[:, :2] - s.base.target[:, :2]
        search = SEARCH_SPEED * to / jnp.linalg.norm(to, axis=1, keepdims=True)
        search = jnp.concatenate([-jnp.ones((b, 2)), search], axis=1)
        teacher, active, memory = teach(s, memory, prev, jnp.zeros(b, bool))
        action = jnp.where(active[:, None], teacher, search)
        out = env.step_batch(keys, s, action, params, kernel="auto")
        return out, memory, action

    memory = jax.tree.map(lambda x: jnp.broadcast_to(x, (b,) + x.shape), tg.TouchMemory.empty())
    prev = jnp.zeros((b, 4))
    infos = []
    for _ in range(cfg.task.episode_steps):
        (_, states, _, _, _, info), memory, prev = step(states, memory, prev)
        infos.append(jax.device_get(info))
    assert not any(np.any(i["blowup"]) for i in infos)
    reach, far = slice(0, B_REACH), slice(B_REACH, None)
    assert np.all(np.ptp(placed[reach], axis=0) > 0.1)  # spread over the region
    success = np.asarray(infos[-1]["success"])
    assert success[reach].mean() >= 0.4, success
    turns = np.max([np.abs(i["wrap_angle"]) for i in infos], axis=0) / (2 * np.pi)
    assert np.all(turns[reach][success[reach]] >= 0.5), turns  # held by a wrap, not a push
    assert not any(np.any(i["encounter"][far]) for i in infos)
    assert not np.any(success[far])
