"""Static equilibria against beam theory, reached by damped dynamic relaxation (float64)."""

import jax.numpy as jnp
import numpy as np

from jaxiil.rod.boundary import base_at_rest
from jaxiil.rod.geometry import SHEAR_COEFFICIENT, straight_rod
from jaxiil.rod.loads import tip_loads
from jaxiil.rod.stability import stable_dt
from jaxiil.rod.step import Scene

from .conftest import AREA, RADIUS, RHO, SECOND_MOMENT, run


def relax(params, state, duration, loads=None, rigid_clamp=False, dt_fraction=0.8):
    dt = dt_fraction * stable_dt(params)
    scene = Scene(
        params=params,
        dt=jnp.asarray(dt),
        base=base_at_rest(state),
        rigid_clamp=rigid_clamp,
        **({} if loads is None else {"loads": loads}),
    )
    steps = int(np.ceil(duration / dt / 10))
    final, saved, _ = run(scene, state, 10, steps)
    return final, saved


def test_cantilever_under_gravity_matches_euler_bernoulli(x64):
    # small deflection: tip sag ~3 % of L
    E, L, n = 1e7, 0.2, 50
    params, state = straight_rod(
        n, L, RADIUS, RHO, E, E / 3, direction=(1, 0, 0), normal=(0, 0, 1), damping=30.0
    )
    final, saved = relax(params, state, 0.6)
    q = RHO * AREA * 9.81
    bernoulli = q * L**4 / (8 * E * SECOND_MOMENT)
    shear = q * L**2 / (2 * SHEAR_COEFFICIENT * (E / 3) * AREA)
    sag = -float(final.x[2, -1])
    # settled: the last two saves agree far better than the tolerance
    assert abs(float(saved.x[-1, 2, -1] - saved.x[-2, 2, -1])) < 1e-3 * bernoulli
    assert abs(sag / bernoulli - 1) < 0.02
    # the remaining 1 % is Timoshenko's shear deflection, which the rod also models
    assert abs(sag / (bernoulli + shear) - 1) < 0.002


def test_pyelastica_style_rigid_clamp_converges_only_at_first_order(x64):
    # why jaxiil's default clamp holds element 0 through its half element instead
    E, L = 1e7, 0.2
    errors = []
    for n in (25, 50):
        params, state = straight_rod(
            n, L, RADIUS, RHO, E, E / 3, direction=(1, 0, 0), normal=(0, 0, 1), damping=30.0
        )
        final, _ = relax(params, state, 0.5, rigid_clamp=True)
        q = RHO * AREA * 9.81
        exact = q * L**4 / (8 * E * SECOND_MOMENT) + q * L**2 / (
            2 * SHEAR_COEFFICIENT * (E / 3) * AREA
        )
        errors.append(abs(-float(final.x[2, -1]) / exact - 1))
    order = np.log2(errors[0] / errors[1])
    assert errors[1] > 0.02 and 0.7 < order < 1.3


def arc_tip(L, curvature):
    """Tip of a rod along +x from the origin bent into an arc of the given curvature towards -z."""
    phi = curvature * L
    return np.array([np.sin(phi) / curvature, 0.0, -(1 - np.cos(phi)) / curvature])


def test_end_moment_bends_a_circular_arc_and_converges(x64):
    E, L = 1e6, 0.3
    M = 0.5 * np.pi * E * SECOND_MOMENT / L  # a quarter circle
    errors = []
    for n in (25, 50, 100):
        params, state = straight_rod(
            n,
            L,
            RADIUS,
            RHO,
            E,
            E / 3,
            direction=(1, 0, 0),
            normal=(0, 0, 1),
            damping=12.0,
            gravity=(0, 0, 0),
        )
        final, saved = relax(params, state, 2.0, loads=tip_loads(state, torque=[0.0, M, 0.0]))
        tip = np.asarray(final.x[:, -1])
        errors.append(np.linalg.norm(tip - arc_tip(L, M / (E * SECOND_MOMENT))) / L)
    assert errors[-1] < 0.01
    assert errors[0] > errors[1] > errors[2]
    order = np.log2(errors[1] / errors[2])
    print("end-moment tip errors / L:", errors, "observed order", order)
    assert order > 0.8


def test_axial_tip_load_stretches_by_FL_over_EA(x64):
    E, L, n = 1e6, 0.3, 20
    F = 2.0  # F / EA ~ 0.4 %
    params, state = straight_rod(n, L, RADIUS, RHO, E, E / 3, damping=40.0, gravity=(0, 0, 0))
    final, _ = relax(params, state, 0.5, loads=tip_loads(state, force=[0.0, 0.0, -F]))
    stretch = -float(final.x[2, -1]) - L
    assert abs(stretch / (F * L / (E * AREA)) - 1) < 0.01


def test_tip_shear_load_on_a_short_thick_rod_shows_timoshenko_shear(x64):
    E, L, n = 1e6, 0.05, 20  # L / r ~ 4: shear is ~12 % of the deflection
    G = E / 3
    F = 0.01
    params, state = straight_rod(
        n,
        L,
        RADIUS,
        RHO,
        E,
        G,
        direction=(0, 0, -1),
        normal=(1, 0, 0),
        damping=300.0,
        gravity=(0, 0, 0),
    )
    final, _ = relax(params, state, 0.1, loads=tip_loads(state, force=[F, 0.0, 0.0]))
    deflection = float(final.x[0, -1])
    bernoulli = F * L**3 / (3 * E * SECOND_MOMENT)
    timoshenko = bernoulli + F * L / (SHEAR_COEFFICIENT * G * AREA)
    assert abs(deflection / timoshenko - 1) < 0.02
    assert deflection / bernoulli - 1 > 0.08
