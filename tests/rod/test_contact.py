"""Penalty contact: resting on a plane and on a cylinder, and Coulomb friction on a slope."""

import jax.numpy as jnp
import numpy as np
import pytest

from jaxiil.rod.contact import closest_to_line, cylinder_distance
from jaxiil.rod.geometry import straight_rod
from jaxiil.rod.step import Scene
from jaxiil.rod.types import Cylinders, Planes, default_contact

from .conftest import RADIUS, RHO, run


def planes(points, normals, friction):
    return Planes(
        point=jnp.asarray(np.array(points).T),
        normal=jnp.asarray(np.array(normals).T),
        friction=jnp.asarray(friction),
    )


def test_rod_comes_to_rest_on_the_plane_with_small_penetration():
    E, L, n = 1e6, 0.3, 20
    params, state = straight_rod(
        n,
        L,
        RADIUS,
        RHO,
        E,
        E / 3,
        base=(-0.15, 0, RADIUS + 0.002),
        direction=(1, 0, 0),
        normal=(0, 0, 1),
        damping=5.0,
    )
    ground = planes([[0, 0, 0]], [[0, 0, 1]], [0.5])
    scene = Scene(params=params, dt=jnp.asarray(1e-4), planes=ground, contact=default_contact())
    final, _, forces = run(scene, state, 10, 1000)
    penetration = RADIUS - np.asarray(final.x[2])
    assert np.max(penetration) < 0.05 * RADIUS
    weight = float(jnp.sum(params.node_mass)) * 9.81
    np.testing.assert_allclose(float(jnp.sum(forces[-1][2])), weight, rtol=0.01)
    assert np.max(np.abs(np.asarray(final.v))) < 1e-3


def test_rod_pushed_onto_a_cylinder_rests_on_it_and_balances_the_push():
    # a stiff rod across a horizontal cylinder (axis y), pressed down by a force at its middle
    E, L, n = 1e8, 0.2, 20
    R = 0.03
    params, state = straight_rod(
        n,
        L,
        RADIUS,
        RHO,
        E,
        E / 3,
        base=(-0.1, 0, R + RADIUS + 0.001),
        direction=(1, 0, 0),
        normal=(0, 0, 1),
        damping=50.0,
        gravity=(0, 0, 0),
    )
    push = 2.0
    node_forces = jnp.zeros_like(state.x).at[2, n // 2].set(-push)
    cyl = Cylinders(
        center=jnp.zeros((3, 1)),
        axis=jnp.asarray([[0.0], [1.0], [0.0]]),
        radius=jnp.asarray([R]),
        half_length=jnp.asarray([0.05]),
        friction=jnp.asarray([0.0]),
        velocity=jnp.zeros((3, 1)),
        omega=jnp.zeros((3, 1)),
    )
    from jaxiil.rod.types import Loads

    scene = Scene(
        params=params,
        dt=jnp.asarray(2e-5),
        cylinders=cyl,
        contact=default_contact(),
        loads=Loads(node_forces=node_forces),
    )
    final, _, forces = run(scene, state, 10, 2000)
    centre = np.asarray(final.x[:, n // 2])
    penetration = (R + RADIUS) - np.linalg.norm(centre[[0, 2]])
    assert 0 < penetration < 0.05 * RADIUS
    np.testing.assert_allclose(float(jnp.sum(forces[-1][2])), push, rtol=0.01)


def test_closest_point_to_the_axis_line_against_brute_force(x64):
    rng = np.random.default_rng(3)
    a, b, c = (rng.normal(size=(3, 50)) for _ in range(3))
    axis = rng.normal(size=(3, 50))
    axis /= np.linalg.norm(axis, axis=0)
    s = np.asarray(closest_to_line(*(jnp.asarray(v) for v in (a, b, c, axis))))
    grid = np.linspace(0, 1, 2001)
    for i in range(50):
        p = a[:, i, None] + grid[None] * (b - a)[:, i, None] - c[:, i, None]
        dist = np.linalg.norm(p - (axis[:, i] @ p) * axis[:, i, None], axis=0)
        assert abs(grid[np.argmin(dist)] - s[i]) <= 1e-3


@pytest.mark.parametrize(
    "point, distance, normal",
    [
        ((0.05, 0, 0), 0.02, (1, 0, 0)),  # beside the side wall
        ((0, 0, 0.15), 0.05, (0, 0, 1)),  # above the top cap
        (
            (0.04, 0, 0.13),
            np.hypot(0.01, 0.03),
            (0.01 / np.hypot(0.01, 0.03), 0, 0.03 / np.hypot(0.01, 0.03)),
        ),
        ((0.025, 0, 0), -0.005, (1, 0, 0)),  # inside, nearest the wall
        ((0, 0, 0.095), -0.005, (0, 0, 1)),
    ],  # inside, nearest the cap
)
def test_capped_cylinder_signed_distance(x64, point, distance, normal):
    d, nrm = cylinder_distance(
        jnp.asarray(point, float),
        jnp.zeros(3),
        jnp.asarray([0.0, 0, 1]),
        jnp.asarray(0.03),
        jnp.asarray(0.1),
    )
    np.testing.assert_allclose(float(d), distance, atol=1e-12)
    np.testing.assert_allclose(np.asarray(nrm), normal, atol=1e-12)


@pytest.mark.parametrize("slope_deg, holds", [(15.0, True), (40.0, False)])
def test_friction_holds_below_the_friction_angle_and_slides_above(slope_deg, holds):
    mu = 0.5  # friction angle 26.6 degrees
    E, L, n = 1e6, 0.2, 10
    th = np.radians(slope_deg)
    normal = np.array([np.sin(th), 0.0, np.cos(th)])
    downhill = np.array([np.cos(th), 0.0, -np.sin(th)])
    # lying across the slope (along y), resting on it from the start
    params, state = straight_rod(
        n,
        L,
        RADIUS,
        RHO,
        E,
        E / 3,
        base=(0, -0.1, 0),
        direction=(0, 1, 0),
        normal=tuple(normal),
        damping=0.0,
    )
    slope = planes([-(RADIUS - 1e-5) * normal], [normal], [mu])
    scene = Scene(params=params, dt=jnp.asarray(1e-4), planes=slope, contact=default_contact())
    final, saved, _ = run(scene, state, 10, 1000)  # 1 s
    travel = float(np.mean(np.asarray(final.x - state.x).T @ downhill))
    if holds:
        assert abs(travel) < 1e-3  # creep below 1 mm over a second
    else:
        expected = 0.5 * 9.81 * (np.sin(th) - mu * np.cos(th)) * 1.0**2
        assert abs(travel / expected - 1) < 0.05
