"""Object shapes: mass properties, resting on the ground, falling over, the arm's reaction."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxiil.arm import config as C
from jaxiil.arm import objects as O

DT = 1e-4


def test_cylinder_mass_properties_are_the_solid_cylinder_ones():
    r, h, m = 0.035, 0.14, 0.1
    body, com_h = O.make_body("cylinder", r, h, m, 0.5, 0.5)
    assert float(com_h) == pytest.approx(h / 2)
    inertia = np.linalg.inv(np.asarray(body.inertia_inv))
    np.testing.assert_allclose(
        np.diag(inertia), [m * (3 * r**2 + h**2) / 12] * 2 + [m * r**2 / 2], rtol=1e-5
    )


@jax.jit
def _simulate(body, state, steps_force):
    def body_fn(st, f):
        mid = O.half_kinematic(st, 0.5 * DT)
        fg, tg = O.ground_wrench(body, mid, DT)
        st = O.dynamic(body, mid, fg + f, tg, jnp.array([0.0, 0.0, -9.81]), DT)
        return O.half_kinematic(st, 0.5 * DT), st.position

    return jax.lax.scan(body_fn, state, steps_force)


@pytest.mark.parametrize("shape", C.SHAPES)
def test_every_shape_rests_on_the_ground(shape):
    body, com_h = O.make_body(shape, 0.035, 0.14, 0.1, 0.5, 0.5)
    state = O.place(body, jnp.array([0.05, 0.0]), 0.3, com_h)
    end, _ = _simulate(body, state, jnp.zeros((5000, 3)))
    # sinks by about m g / k_total = g / omega^2 = 27 um and stays put
    assert float(end.position[2]) == pytest.approx(
        float(com_h) - 9.81 / O.GROUND_OMEGA**2, abs=1e-5
    )
    np.testing.assert_allclose(np.asarray(end.position[:2]), [0.05, 0.0], atol=1e-5)
    assert float(O.tilt_cosine(end)) > 0.99999


def test_a_push_below_friction_only_creeps_and_above_it_slides_at_the_coulomb_rate():
    m, mu = 0.1, 0.5
    # low and wide, so that a push at the centre of mass slides it rather than tipping it
    body, com_h = O.make_body("cylinder", 0.05, 0.04, m, 0.5, mu)
    state = O.place(body, jnp.zeros(2), 0.0, com_h)
    weight, t = m * 9.81, 0.5
    steps = int(t / DT)
    push = lambda f: jnp.tile(jnp.array([f, 0.0, 0.0]), (steps, 1))  # noqa: E731
    held, _ = _simulate(body, state, push(0.2 * weight))
    slid, _ = _simulate(body, state, push(0.8 * weight))
    # below mu m g: the regularised friction's creep F / gamma, gamma = 0.3 m / dt in total
    creep = 0.2 * weight / (O.GROUND_FRICTION_DAMPING * m / DT) * t
    assert float(held.position[0]) == pytest.approx(creep, rel=0.2)
    # above: x = (F - mu m g) t^2 / (2 m)
    expected = (0.8 - mu) * 9.81 * t**2 / 2
    assert float(slid.position[0]) == pytest.approx(expected, rel=0.03)


def _tilted(body, com_h, angle):
    c, s = math.cos(angle), math.sin(angle)
    rot = jnp.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
    low = -float(jnp.min((rot @ body.rim)[2]))
    state = O.place(body, jnp.zeros(2), 0.0, com_h)
    return state.replace(rotation=rot, position=jnp.array([0.0, 0.0, low]))


def test_tilted_past_its_balance_angle_it_falls_over_and_short_of_it_rights_itself():
    r, h = 0.02, 0.2
    body, com_h = O.make_body("cylinder", r, h, 0.1, 0.5, 0.9)
    balance = math.atan(r / (h / 2))  # 11.3 degrees: the centre of mass above the rim
    fallen, _ = _simulate(
        body, _tilted(body, com_h, balance + math.radians(4)), jnp.zeros((8000, 3))
    )
    assert float(O.tilt_cosine(fallen)) < math.cos(math.radians(80))
    assert float(fallen.position[2]) == pytest.approx(r, abs=2e-3)  # lying on its side
    upright, _ = _simulate(
        body, _tilted(body, com_h, balance - math.radians(4)), jnp.zeros((8000, 3))
    )
    assert float(O.tilt_cosine(upright)) > math.cos(math.radians(1))


@pytest.mark.parametrize("shape", C.SHAPES)
def test_every_shape_has_consistent_mass_properties(shape):
    m = 0.1
    body, com_h = O.make_body(shape, 0.035, 0.14, m, 0.5, 0.5)
    p = body.parts
    vol = np.pi * np.asarray(p.radius) ** 2 * 2 * np.asarray(p.half_length)
    m_i = m * vol / vol.sum()
    # the body frame sits on the centre of mass
    np.testing.assert_allclose(np.asarray(p.offset) @ m_i, 0.0, atol=1e-8)
    inertia = np.asarray(body.inertia)
    np.testing.assert_allclose(inertia, inertia.T, atol=1e-12)
    assert np.all(np.linalg.eigvalsh(inertia) > 0)
    np.testing.assert_allclose(inertia @ np.asarray(body.inertia_inv), np.eye(3), atol=1e-4)
    # standing on the ground: the lowest rim point at z = 0, nothing below
    assert float(com_h) > 0 and float(jnp.min(body.rim[2])) == pytest.approx(-float(com_h))
    assert float(O.footprint_radius(body)) >= float(jnp.max(p.radius)) - 1e-6
    assert O.n_parts(shape) == p.radius.shape[0]
