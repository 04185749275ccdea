"""Contact, encounter, wrap angle and the lift test, against geometry and scripted physics."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxiil import rod
from jaxiil.arm import interaction
from jaxiil.arm import tendons as td
from jaxiil.rod import math as rm

from .helpers import with_object

KEY = jax.random.PRNGKey(11)


def _element_gaps(x, centre, rotation, radius, half_height, arm_radius, samples=41):
    """Surface gap of each element (a capsule) to a capped cylinder, by dense sampling, (n,)."""
    a, b = x[:, :-1], x[:, 1:]
    s = np.linspace(0.0, 1.0, samples)
    pts = a[:, :, None] + (b - a)[:, :, None] * s  # (3, n, samples)
    rel = np.einsum("ji,jns->ins", rotation, pts - centre[:, None, None])  # body frame
    d_r = np.hypot(rel[0], rel[1]) - radius
    d_z = np.abs(rel[2]) - half_height
    outside = np.hypot(np.maximum(d_r, 0), np.maximum(d_z, 0))
    dist = np.where((d_r > 0) | (d_z > 0), outside, np.maximum(d_r, d_z))
    return dist.min(axis=1) - arm_radius


def test_push_finds_contact_on_the_touching_elements_and_records_the_encounter_once(arm):
    params = with_object(arm.params, radius=0.035, height=0.14, mass=0.1, at=(0.075, 0.0))
    _, s = arm.reset(KEY, params)
    push = jnp.array([-1.0, -1.0, 1.0, 0.0])
    first, infos = None, []
    for k in range(5):
        _, s, _, _, _, info = arm.step(KEY, s, push, params)
        infos.append(info)
        contact = np.asarray(info["contact"])
        gaps = _element_gaps(
            np.asarray(s.rod.x),
            np.asarray(s.obj.position),
            np.asarray(s.obj.rotation),
            float(s.body.parts.radius[0]),
            float(s.body.parts.half_length[0]),
            arm.cfg.arm.radius,
        )
        assert np.all(np.isfinite(gaps))
        # an element is in contact for the step if it touched at any substep: every element
        # overlapping the object at the end is (1 mm deep is 3 N of spring, more than the
        # contact damping can cancel for a separating element, which would take 2 m/s), and
        # none that stayed farther than it can move in a step (2 cm at 0.1 m/s) ever is
        pressed = gaps < -1e-3
        assert np.all(contact[pressed]), k
        assert not np.any(contact & (gaps > 0.03)), k
        force = np.asarray(info["contact_force"])
        assert np.all(force[~contact] <= arm.params.contact_threshold)
        if first is None and contact.any():
            first = k
    assert first is not None, "the pushed object was never touched"
    phases = [int(i["phase"]) for i in infos]
    assert phases == [0] * first + [1] * (5 - first)
    t_enc = [float(i["encounter_time"]) for i in infos]
    assert all(t == -1.0 for t in t_enc[:first])
    assert t_enc[first] == pytest.approx((first + 1) * arm.cfg.task.control_dt, rel=1e-5)
    assert all(t == t_enc[first] for t in t_enc[first:])  # recorded once, never overwritten
    loc = float(infos[first]["encounter_location"])
    contact_first = np.asarray(infos[first]["contact"])
    assert contact_first[int(loc * arm.cfg.arm.n_elem)]
    assert all(float(i["encounter_location"]) == loc for i in infos[first:])


def test_encounter_force_starts_the_encounter_at_the_first_step_pushed_that_hard(arm):
    """`encounter_force` F > 0: the phase starts at the first step whose mean force on an
    element exceeds F, however early a substep's peak crossed `contact_threshold`; with
    `exploration_encounter` B, that step's exploration reward, and only that step's, is B
    higher (paid once, at the push, not at the graze before it)."""
    base = with_object(arm.params, radius=0.035, height=0.14, mass=0.1, at=(0.075, 0.0))
    push = jnp.array([-1.0, -1.0, 1.0, 0.0])

    def run(force_limit, bonus=0.0, steps=8):
        params = base.replace(encounter_force=jnp.float32(force_limit))
        params = params.replace(
            weights=params.weights.replace(exploration_encounter=jnp.float32(bonus))
        )
        _, s = arm.reset(KEY, params)
        out = []
        for _ in range(steps):
            _, s, _, _, _, info = arm.step(KEY, s, push, params)
            out.append(
                (
                    int(info["phase"]),
                    float(np.max(info["contact_force"])),
                    bool(np.any(info["contact"])),
                    float(info["reward_exploration"]),
                )
            )
        return [np.array(v) for v in zip(*out, strict=True)]

    phase0, force, contact, r_exp = run(0.0)
    assert contact.any(), "the pushed object was never touched"
    np.testing.assert_array_equal(phase0, np.cumsum(contact) > 0)  # the default: first contact
    pushed_forces = np.sort(force[force > 0])
    # a limit above the first touch's mean force and below the hardest push of the run
    limit = 0.5 * (pushed_forces[0] + pushed_forces[-1])
    assert pushed_forces[0] < limit < pushed_forces[-1]
    phase, force_again, contact_again, r_exp_again = run(limit)
    # the physics does not see the limit; only when the encounter starts does
    np.testing.assert_array_equal(force_again, force)
    np.testing.assert_array_equal(contact_again, contact)
    np.testing.assert_array_equal(r_exp_again, r_exp)
    np.testing.assert_array_equal(phase, np.cumsum(force > limit) > 0)
    assert np.argmax(phase) > np.argmax(phase0)  # later than the first contact
    never, *_ = run(1.0e4)
    assert not never.any()
    # the search's bonus lands on the onset step of the phase it is given, nothing else moves
    for limit_i, phase_i in ((limit, phase), (0.0, phase0)):
        phase_b, force_b, _, r_exp_b = run(limit_i, bonus=3.0)
        np.testing.assert_array_equal(force_b, force)
        np.testing.assert_array_equal(phase_b, phase_i)
        expected = r_exp + 3.0 * (np.arange(len(phase_i)) == np.argmax(phase_i))
        np.testing.assert_allclose(r_exp_b, expected, atol=1e-5)


def _ring(n_nodes, centre, radius, z, turns):
    phi = np.linspace(0.0, 2.0 * np.pi * turns, n_nodes)
    return np.stack(
        [centre[0] + radius * np.cos(phi), centre[1] + radius * np.sin(phi), np.full(n_nodes, z)]
    )


@pytest.mark.parametrize("turns", [1.0, 0.5, -0.75])
def test_wrap_angle_of_a_scripted_loop(turns):
    centre = np.array([0.02, -0.01, 0.07])
    x = _ring(21, centre, 0.047, 0.08, turns)
    wrap = interaction.wrap_angle(
        jnp.asarray(x), jnp.asarray(centre), jnp.array([0.0, 0.0, 1.0]), 0.057, 0.08
    )
    assert float(wrap) == pytest.approx(2.0 * np.pi * turns, abs=np.deg2rad(1.0))
    # nodes far from the object (the arm above it) do not count
    x_high = x.copy()
    x_high[2, :10] = 0.5
    far = interaction.wrap_angle(
        jnp.asarray(x_high), jnp.asarray(centre), jnp.array([0.0, 0.0, 1.0]), 0.057, 0.08
    )
    assert abs(float(far)) == pytest.approx(abs(2.0 * np.pi * turns) * 10 / 20, abs=np.deg2rad(1.0))


def test_contact_force_of_a_pressed_loop_is_the_penalty_law():
    """A full loop pressed 1 mm into a cylinder: every element bears k l pen, radially."""
    n, r_arm, r_obj, pen = 20, 0.012, 0.035, 0.001
    params, _ = rod.straight_rod(n, 0.3, r_arm, 1100.0, 1e6, 1e6 / 3)
    centre = np.array([0.0, 0.0, 0.07])
    # node ring radius chosen so that each element's midpoint sits pen deep
    mid_radius = r_obj + r_arm - pen
    half_angle = np.pi / n
    x = _ring(n + 1, centre, mid_radius / np.cos(half_angle), 0.07, 1.0)
    state = rod.RodState(
        x=jnp.asarray(x, jnp.float32),
        v=jnp.zeros((3, n + 1)),
        Q=jnp.broadcast_to(jnp.eye(3)[:, :, None], (3, 3, n)),
        omega=jnp.zeros((3, n)),
        t=jnp.zeros(()),
        blown_up=jnp.zeros((), bool),
    )
    cyl = rod.Cylinders(
        center=jnp.asarray(centre[:, None], jnp.float32),
        axis=jnp.array([[0.0], [0.0], [1.0]]),
        radius=jnp.array([r_obj]),
        half_length=jnp.array([0.07]),
        friction=jnp.array([0.5]),
        velocity=jnp.zeros((3, 1)),
        omega=jnp.zeros((3, 1)),
    )
    contact = rod.default_contact()
    f = np.asarray(interaction.object_contact_forces(params, state, cyl, contact, 1e-4))
    l_elem = float(params.rest_lengths[0])
    expected = float(contact.stiffness) * l_elem * pen
    np.testing.assert_allclose(np.linalg.norm(f, axis=0), expected, rtol=1e-3)
    mids = 0.5 * (x[:, 1:] + x[:, :-1]) - centre[:, None]
    cos = np.sum(f * mids, axis=0) / (np.linalg.norm(f, axis=0) * np.linalg.norm(mids, axis=0))
    np.testing.assert_allclose(cos, 1.0, atol=1e-4)  # pushed outwards, away from the axis
    wrap = interaction.wrap_angle(
        state.x,
        jnp.asarray(centre, jnp.float32),
        jnp.array([0.0, 0.0, 1.0]),
        r_obj + r_arm + 0.01,
        0.08,
    )
    assert float(wrap) == pytest.approx(2.0 * np.pi, abs=np.deg2rad(1.0))


def _coiled_arm(params, n, length, straight, bend_radius, coil_radius):
    """An arm hanging straight, bending 90 degrees, then coiling horizontally (left turns).

    Built by the rod's own discrete kinematics (Q_{i+1} = exp(-[kappa D]x) Q_i, x_{i+1} =
    x_i + l d3_i), so the curvature the rod measures is exactly `kappa`.
    """
    l = length / n
    s = np.arange(1, n) * l
    bend_end = straight + 0.5 * np.pi * bend_radius
    kappa = np.zeros((3, n - 1))
    kappa[1] = np.where((s > straight) & (s <= bend_end), 1.0 / bend_radius, 0.0)
    kappa[0] = np.where(s > bend_end, 1.0 / coil_radius, 0.0)
    q = np.zeros((3, 3, n))
    x = np.zeros((3, n + 1))
    q[:, :, 0] = np.asarray(params.base_directors)
    x[:, 0] = np.asarray(params.base_start)
    for i in range(n):
        x[:, i + 1] = x[:, i] + l * q[2, :, i]
        if i < n - 1:
            q[:, :, i + 1] = np.asarray(
                rm.rotate_directors(jnp.asarray(q[:, :, i]), jnp.asarray(kappa[:, i] * l))
            )
    coil = x[:, np.searchsorted(s, bend_end) + 1 :]
    return x, q, kappa, coil[:2].mean(axis=1)


def _wrap_and_lift(arm, touching: bool):
    """A scripted grasp: the arm coiled round a tall, light cylinder, pre-curved to squeeze it
    (rest curvature 1.3 x the coil's), then the lift test."""
    cfg = arm.cfg
    r_obj = 0.02
    params = with_object(
        arm.params, radius=r_obj, height=0.30, mass=0.02, friction=0.8, at=(0.0, 0.0)
    )
    _, s = arm.reset(KEY, params)
    x, q, kappa, centre = _coiled_arm(
        params, cfg.arm.n_elem, cfg.arm.length, 0.07, 0.03, r_obj + cfg.arm.radius
    )
    rest_kappa = kappa.copy()
    rest_kappa[0] *= 1.3
    rod_state = s.rod.replace(x=jnp.asarray(x, jnp.float32), Q=jnp.asarray(q, jnp.float32))
    # the tendons were routed on the straight arm; slack them on the coiled one
    lengths = td.path_lengths(
        rod_state,
        params.tendon_offsets,
        params.tendon_anchors,
        params.base_start,
        params.base_directors,
    )
    params = params.replace(
        rod_unit=params.rod_unit.replace(rest_kappa=jnp.asarray(rest_kappa, jnp.float32)),
        tendon_rest_length=lengths + 0.001,
    )
    where = centre if touching else np.array([0.14, -0.14])
    obj = s.obj.replace(position=s.obj.position.at[:2].set(jnp.asarray(where, jnp.float32)))
    s = s.replace(rod=rod_state, obj=obj)
    infos = []
    for _ in range(cfg.task.episode_steps):
        _, s, _, term, _, info = arm.step(KEY, s, jnp.array([-1.0, -1.0, 0.0, 0.0]), params)
        infos.append(info)
    assert bool(term)
    return infos


def test_scripted_wrap_is_a_full_turn_and_lifts_the_object(arm):
    infos = _wrap_and_lift(arm, touching=True)
    first = infos[0]
    assert bool(first["encounter"]) and int(first["phase"]) == 1
    # one coil of the arm round the object (plus the bend leading into it)
    wrap = np.rad2deg(abs(float(first["wrap_angle"])))
    assert 330.0 < wrap < 420.0
    assert float(first["enclosure"]) == pytest.approx(wrap / 360.0, rel=1e-5)
    assert int(np.sum(first["contact"])) >= 8  # distributed along the coil
    h = arm.cfg.task.lift_height
    assert float(infos[-1]["object_rise"]) >= 0.5 * h
    assert bool(infos[-1]["success"])
    assert not any(bool(i["blowup"]) for i in infos)


def test_an_arm_that_never_touches_the_object_fails_the_lift(arm):
    infos = _wrap_and_lift(arm, touching=False)
    assert not any(bool(i["encounter"]) for i in infos)
    assert abs(float(infos[-1]["object_rise"])) < 1e-3
    assert not bool(infos[-1]["success"])


def test_the_phase_oracle_appends_the_env_phase_and_changes_nothing_else(arm):
    """`sensors.phase_oracle` (a diagnostic): the observation gains one last entry, the phase
    of the step just taken (0 at reset), and the 36 IMU numbers, the physics and the rewards
    stay those of the blind env, step for step."""
    from jaxiil.arm import config as arm_config
    from jaxiil.arm import env as arm_env

    from .conftest import TEST_CONFIG

    oracle_env = arm_env.make_env(
        arm_config.from_dict({**TEST_CONFIG, "sensors": {"phase_oracle": True}})
    )
    assert oracle_env.observation_size == arm.env.observation_size + 1 == 37
    params = with_object(arm.params, radius=0.035, height=0.14, mass=0.1, at=(0.075, 0.0))
    push = jnp.array([-1.0, -1.0, 1.0, 0.0])
    reset, step = jax.jit(oracle_env.reset), jax.jit(oracle_env.step)
    obs_o, s_o = reset(KEY, params)
    obs_b, s_b = arm.reset(KEY, params)
    assert obs_o.shape == (37,) and float(obs_o[-1]) == 0.0
    np.testing.assert_array_equal(obs_o[:36], obs_b)
    phases = []
    for _ in range(6):
        obs_o, s_o, r_o, *_, info_o = step(KEY, s_o, push, params)
        obs_b, s_b, r_b, *_, info_b = arm.step(KEY, s_b, push, params)
        np.testing.assert_array_equal(obs_o[:36], obs_b)
        assert float(r_o) == float(r_b)
        assert float(obs_o[-1]) == float(info_o["phase"]) == float(info_b["phase"])
        np.testing.assert_array_equal(info_o["terminal_obs"][:36], info_b["terminal_obs"])
        phases.append(int(info_o["phase"]))
    assert phases[0] == 0 and phases[-1] == 1  # the push met the object within the steps
