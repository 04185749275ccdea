"""Tendon loads against Cosserat statics (Rucker & Webster 2011): curvature, twist, slack."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxiil import rod
from jaxiil.arm import tendons as td
from jaxiil.rod import integrator
from jaxiil.rod.strains import curvature

L, R, E, RHO_T = 0.30, 0.012, 1.0e6, 0.008
G = E / 3.0
EI = E * np.pi * R**4 / 4.0
GJ = G * np.pi * R**4 / 2.0
# critical damping of the first bending mode (omega_1 ~ 7 rad/s): 1.5 s settles to ~1e-5
DAMPING, SETTLE = 14.0, 15000


def _rod(n):
    return rod.straight_rod(
        n, L, R, 1100.0, E, G, base=(0, 0, 0), damping=DAMPING, gravity=(0.0, 0.0, 0.0)
    )


@functools.partial(jax.jit, static_argnums=(0,))
def _settle(n, offsets, anchors, fixed_tension, elastic, spool, rest_length, stiffness):
    """Run the rod to rest under the tendons; tension fixed or from the tendon's elasticity."""
    params, state = _rod(n)
    base = rod.base_at_rest(state)

    def body(st, _):
        # tendon forces at the substep's midpoint configuration, as the rod's own forces are
        # (evaluated at its start, a stiff tendon pumps energy into the rod: see env.py)
        mid = integrator.kinematic_half(st, 0.5e-4)
        lengths = td.path_lengths(mid, offsets, anchors, base.position, base.directors)
        t_elastic = td.tension(lengths, rest_length, spool, stiffness)
        tens = jnp.where(elastic, t_elastic, fixed_tension)
        f, t = td.all_tendon_loads(mid, offsets, anchors, base.position, base.directors, tens)
        scene = rod.Scene(
            params=params,
            dt=jnp.asarray(1e-4),
            base=base,
            loads=rod.Loads(element_forces=f, element_torques=t),
        )
        st, _ = rod.substep(scene, st)
        return st, None

    final, _ = jax.lax.scan(body, state, None, length=SETTLE)
    lengths = td.path_lengths(final, offsets, anchors, base.position, base.directors)
    return final, curvature(params, final.Q), td.tension(lengths, rest_length, spool, stiffness)


def _run(
    n,
    routing,
    tension=(0.0, 0.0),
    elastic=False,
    spool=(0.0, 0.0),
    slack=0.0,
    stiffness=1.0e4,
    turns=0.5,
):
    off, anc = td.routing_offsets(routing, n, L, RHO_T, turns, 0.0)
    off, anc = jnp.asarray(off, jnp.float32), jnp.asarray(anc, jnp.float32)
    _, straight = _rod(n)
    base = rod.base_at_rest(straight)
    rest = td.path_lengths(straight, off, anc, base.position, base.directors) + slack
    return _settle(
        n,
        off,
        anc,
        jnp.asarray(tension, jnp.float32),
        jnp.asarray(elastic),
        jnp.asarray(spool, jnp.float32),
        rest,
        jnp.asarray(stiffness, jnp.float32),
    )


@pytest.mark.parametrize("n", [10, 20])
def test_straight_tendon_bends_with_curvature_T_r_over_EI(n):
    T = 0.2
    state, kappa, _ = _run(n, "straight", tension=(T, 0.0))
    kappa = np.asarray(kappa)
    predicted = T * RHO_T / EI  # kappa_2 (about d2): bends towards the tendon at +d1
    np.testing.assert_allclose(kappa[1], predicted, rtol=0.01)
    np.testing.assert_allclose(kappa[[0, 2]], 0.0, atol=1e-4 * predicted)
    # the tip moves towards the tendon side by kappa L^2 / 2 (small deflection)
    tip = np.asarray(state.x[:, -1])
    assert tip[0] == pytest.approx(predicted * L**2 / 2.0, rel=0.02)
    assert abs(tip[1]) < 1e-6


def test_opposite_straight_tendon_bends_the_other_way():
    _, kappa, _ = _run(20, "straight", tension=(0.0, 0.2))
    np.testing.assert_allclose(np.asarray(kappa[1]), -0.2 * RHO_T / EI, rtol=0.01)


@pytest.mark.parametrize("tendon,handedness", [(0, 1.0), (1, -1.0)])
def test_helical_tendon_twists_and_spirals_as_predicted(tendon, handedness):
    T, turns = 0.2, 0.5
    tension = [0.0, 0.0]
    tension[tendon] = T
    _, kappa, _ = _run(20, "helix", tension=tuple(tension), turns=turns)
    kappa = np.asarray(kappa)
    rate = handedness * 2.0 * np.pi * turns / L  # theta'(s) of this tendon
    norm = np.sqrt(1.0 + (RHO_T * rate) ** 2)
    # m = T u x r: twist -T rho^2 theta' / (G J N), bending T rho e_theta / (E I N)
    np.testing.assert_allclose(kappa[2], -T * RHO_T**2 * rate / (GJ * norm), rtol=0.02)
    s_nodes = np.arange(1, 20) * L / 20
    theta = (0.0 if tendon == 0 else np.pi) + rate * s_nodes
    bend = T * RHO_T / (EI * norm)
    np.testing.assert_allclose(kappa[0], -bend * np.sin(theta), atol=0.03 * bend)
    np.testing.assert_allclose(kappa[1], bend * np.cos(theta), atol=0.03 * bend)


def test_slack_tendon_exerts_nothing_and_taut_one_follows_its_elasticity():
    n, k, slack = 20, 1.0e4, 0.001
    off, anc = (
        jnp.asarray(a, jnp.float32) for a in td.routing_offsets("helix", n, L, RHO_T, 0.5, 0)
    )
    _, straight = _rod(n)
    base = rod.base_at_rest(straight)
    lengths = td.path_lengths(straight, off, anc, base.position, base.directors)
    tens = td.tension(lengths, lengths + slack, jnp.array([0.0005, 0.0]), k)
    assert np.all(np.asarray(tens) == 0.0)
    f, t = td.all_tendon_loads(straight, off, anc, base.position, base.directors, tens)
    assert np.all(np.asarray(f) == 0.0) and np.all(np.asarray(t) == 0.0)
    # reeled in less than the slack: the arm stays straight
    state, _, t_end = _run(n, "straight", elastic=True, spool=(0.0005, 0.0), slack=slack)
    assert np.all(np.asarray(t_end) == 0.0)
    assert np.max(np.abs(np.asarray(state.x[:2]))) < 1e-7
    # reeled in 0.5 mm past the slack: taut, with T = k * stretch bending it by T r / (E I)
    state, kappa, t_end = _run(
        n, "straight", elastic=True, spool=(slack + 0.0005, 0.0), slack=slack, stiffness=k
    )
    T = float(t_end[0])
    assert 0.0 < T < k * 0.0005  # the arm shortens the path, so the stretch is below 0.5 mm
    # T read at one instant carries ~1 % of float32 noise (stretch 2e-5 m of a 0.3 m path)
    np.testing.assert_allclose(np.mean(np.asarray(kappa[1])), T * RHO_T / EI, rtol=0.03)
    np.testing.assert_allclose(np.asarray(kappa[1]), T * RHO_T / EI, rtol=0.06)


def test_servo_respects_the_speed_limit_and_reaches_its_target():
    spool = jnp.zeros(2)
    target = td.spool_target(jnp.array([1.0, -1.0]), 0.05)
    np.testing.assert_allclose(np.asarray(target), [0.05, 0.0])
    speed, dt = 0.05, 1e-3
    traj = [spool]
    for _ in range(1500):
        spool = td.servo_step(spool, target, speed, dt)
        traj.append(spool)
    traj = np.asarray(traj)
    assert np.max(np.abs(np.diff(traj, axis=0))) <= speed * dt * (1 + 1e-3)
    np.testing.assert_allclose(traj[-1], [0.05, 0.0], atol=1e-7)
    # 0.05 m at 0.05 m/s takes 1 s: halfway after 0.5 s
    assert traj[500, 0] == pytest.approx(0.025, rel=1e-4)
