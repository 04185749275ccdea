"""The privileged scripted grasp (jaxiil.arm.scripted) on the graspable design.

Truth here is the env's own lift test (the object's centre of mass held >= lift_height / 2 up
through the hold), run by the physics; the oracle only chooses actions. An object out of the
arm's reach is the control: the same script must then never touch it nor pass the test.
"""

from __future__ import annotations

from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxiil.arm import scripted
from jaxiil.arm.register import blind_grasp
from jaxiil.errors import InputError

CONFIG = Path(__file__).resolve().parents[2] / "experiments" / "configs" / "arm_graspable.yaml"
B_REACH, B_FAR = 8, 2
FAR = (-0.4, 0.0)  # 0.2 m behind the base's farthest reach, the finger pointing away from it


@pytest.fixture(scope="module")
def episode():
    env = blind_grasp(config=str(CONFIG))
    params = env.default_params
    act = jax.vmap(scripted.policy(env), in_axes=(None, 0, 0))
    b = B_REACH + B_FAR
    keys = jax.random.split(jax.random.PRNGKey(2026), b)
    _, states = jax.vmap(env.reset, in_axes=(0, None))(keys, params)
    placed = np.asarray(states.obj.position[:, :2]).copy()
    placed[B_REACH:] = FAR
    states = states.replace(
        obj=states.obj.replace(
            position=states.obj.position.at[:, :2].set(jnp.asarray(placed, jnp.float32))
        )
    )

    @jax.jit
    def step(s):
        return env.step_batch(keys, s, act(None, s.step, s), params, kernel="auto")

    infos = []
    for _ in range(env.config.task.episode_steps):
        _, states, _, terminated, _, info = step(states)
        infos.append(jax.device_get(info))
    return env, placed, terminated, infos


@pytest.mark.slow
def test_the_scripted_finger_lifts_objects_placed_across_the_region(episode):
    env, placed, terminated, infos = episode
    assert np.all(np.asarray(terminated))  # every episode ran to its lift test's end
    assert not any(np.any(i["blowup"]) for i in infos)
    reach = slice(0, B_REACH)
    # the placements are the env's own, spread over the region (not one easy spot)
    spread = np.ptp(placed[reach], axis=0)
    assert np.all(spread > 0.1), spread
    success = np.asarray(infos[-1]["success"])[reach]
    assert success.mean() >= 0.3, success
    # a lift that passed really raised the object by half the lift height, held
    rise = np.asarray(infos[-1]["object_rise"])[reach]
    assert np.all(rise[success] >= 0.5 * env.config.task.lift_height)
    # and it was held by a wrap of the finger round it, not by a push
    turns = np.max([np.abs(i["wrap_angle"][reach]) for i in infos], axis=0) / (2 * np.pi)
    assert np.all(turns[success] >= 0.5), turns


@pytest.mark.slow
def test_the_scripted_finger_fails_on_an_object_out_of_reach(episode):
    _, _, _, infos = episode
    far = slice(B_REACH, None)
    assert not any(np.any(i["encounter"][far]) for i in infos)
    assert not np.any(infos[-1]["success"][far])
    assert np.all(np.abs(infos[-1]["object_rise"][far]) < 1e-3)


def test_the_oracle_refuses_a_routing_it_was_not_written_for():
    env = blind_grasp(arm={"n_elem": 10}, task={"dt": 2e-4})  # the default helix routing
    with pytest.raises(InputError, match="finger"):
        scripted.policy(env)


def test_the_oracle_refuses_a_task_too_short_for_its_phases():
    env = blind_grasp(config=str(CONFIG), task={"task_time": 4.0})  # 20 steps before the lift
    with pytest.raises(InputError, match="task_time"):
        scripted.policy(env)


def test_grasp_point_puts_the_object_beside_the_finger_root():
    plan = scripted.FingerGrasp(reach=0.02, side=0.05, elbow_dir=(0.0, 1.0), curl_dir=(1.0, 0.0))
    goal = scripted.grasp_point(plan, jnp.array([0.1, -0.1]))
    np.testing.assert_allclose(np.asarray(goal), [0.1 - 0.05, -0.1 - 0.02], atol=1e-7)


def test_the_contact_teacher_times_its_plan_from_the_first_contact():
    """The teacher says nothing before a contact; after one its elbow rises approach_steps
    later, and after a late contact early enough that the curl ends before the lift."""
    env = blind_grasp(config=str(CONFIG))
    cfg = env.config
    dt, task_steps = cfg.task.control_dt, cfg.task.task_steps
    teach = jax.jit(scripted.contact_teacher(env, approach_steps=10))
    plan = scripted.finger_grasp(env)
    _, state = env.reset(jax.random.PRNGKey(0), env.default_params)

    def at(step, touched_at=None):
        s = state.replace(step=jnp.asarray(step, jnp.int32))
        if touched_at is not None:
            s = s.replace(encounter=jnp.asarray(True), encounter_time=jnp.asarray(touched_at * dt))
        action, active = teach(s)
        return np.asarray(action), bool(active)

    assert not at(7)[1]  # no contact yet: the searcher keeps acting
    action, active = at(5 + 9, touched_at=5)
    assert active and action[0] == -1.0 and action[1] == -1.0  # still approaching, released
    action, _ = at(5 + 10, touched_at=5)
    np.testing.assert_allclose(action[:2], [plan.elbow, -1.0], atol=1e-6)  # the elbow rises
    np.testing.assert_array_equal(action[2:], [0.0, 0.0])  # and the base stops
    # a contact 2 steps before the lift: the plan is pulled forward so the curl is complete
    late = task_steps - 2
    action, _ = at(task_steps, touched_at=late)
    np.testing.assert_allclose(action[:2], [plan.elbow_final, plan.curl], atol=1e-6)


def test_the_blind_teacher_fixes_its_estimate_at_the_contact_and_forgets_it_at_a_reset():
    """Its estimate is the base target plus CONTACT_AHEAD along the command that made the
    contact, kept while the base moves on; with the object really there it acts as the
    privileged teacher does; a new episode clears it."""
    env = blind_grasp(config=str(CONFIG))
    dt = env.config.task.control_dt
    blind = jax.jit(scripted.blind_contact_teacher(env, approach_steps=10))
    oracle = jax.jit(scripted.contact_teacher(env, approach_steps=10))
    _, state = env.reset(jax.random.PRNGKey(0), env.default_params)
    touched = state.replace(
        step=jnp.asarray(6, jnp.int32),
        encounter=jnp.asarray(True),
        encounter_time=jnp.asarray(6 * dt),
        base=state.base.replace(target=state.base.target.at[:2].set(jnp.array([0.05, -0.02]))),
    )
    memory = scripted.BlindMemory.empty()
    no = jnp.asarray(False)
    _, active, memory = blind(state, memory, jnp.array([0.0, 0.0, 1.0, 0.0]), no)
    assert not active and not memory.fixed  # nothing before the contact
    command = jnp.array([-1.0, -1.0, 0.6, 0.8])  # moving along (0.6, 0.8) into the object
    _, active, memory = blind(touched, memory, command, no)
    want = np.array([0.05, -0.02]) + scripted.CONTACT_AHEAD * np.array([0.6, 0.8])
    assert active and bool(memory.fixed)
    np.testing.assert_allclose(np.asarray(memory.estimate), want, atol=1e-6)
    # later steps, other commands: the estimate stays
    later = touched.replace(step=jnp.asarray(9, jnp.int32))
    action, _, memory = blind(later, memory, jnp.array([0.0, 0.0, -1.0, 0.0]), no)
    np.testing.assert_allclose(np.asarray(memory.estimate), want, atol=1e-6)
    # had the object stood at the estimate, the privileged teacher would do the same
    there = later.replace(
        obj=later.obj.replace(position=later.obj.position.at[:2].set(jnp.asarray(want)))
    )
    np.testing.assert_allclose(np.asarray(action), np.asarray(oracle(there)[0]), atol=1e-6)
    _, _, memory = blind(state, memory, command, jnp.asarray(True))
    assert not memory.fixed
