"""`advance_coupled`: the rod stepping together with a subsystem that reads its midpoint state."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxiil import rod
from jaxiil.rod import math as rm
from tests.rod.conftest import RADIUS, RHO

N_SUB = 400


def _rod(gravity=(0.0, 0.0, -9.81), damping=0.0):
    return rod.straight_rod(
        10, 0.3, RADIUS, RHO, 1.0e6, 1.0e6 / 3.0, damping=damping, gravity=gravity
    )


def test_with_constant_loads_it_is_advance(x64):
    """A subsystem that only hands over a fixed clamp and fixed loads changes nothing."""
    params, state = _rod(damping=2.0)
    dt = jnp.asarray(1e-4)
    base = rod.base_at_rest(state)
    loads = rod.Loads(element_torques=jnp.zeros((3, 10)).at[0, -1].set(1e-3))
    scene = rod.Scene(params=params, dt=dt, base=base, loads=loads)

    def couple(mid, aux):
        return scene, aux

    def react(aux, kicked, info):
        return aux, base, base

    expected, _ = jax.jit(rod.advance, static_argnums=2)(scene, state, N_SUB)
    got, aux = jax.jit(
        lambda s: rod.advance_coupled(s, jnp.zeros(()), base, N_SUB, dt, couple, react)
    )(state)
    np.testing.assert_allclose(got.x, expected.x, atol=1e-12)
    np.testing.assert_allclose(got.Q, expected.Q, atol=1e-12)
    np.testing.assert_allclose(got.omega, expected.omega, atol=1e-9)
    assert float(got.t) == pytest.approx(N_SUB * 1e-4)


def test_a_free_rod_and_a_mass_on_a_spring_conserve_momentum(x64):
    """Newton's third law through the coupling: the spring pulls the rod's tip and the mass
    with equal and opposite forces, both evaluated at the midpoint, so the total momentum of
    rod and mass is conserved to rounding, while each alone changes."""
    params, state = _rod(gravity=(0.0, 0.0, 0.0))
    dt = jnp.asarray(1e-4)
    mass, stiffness = 0.02, 50.0
    tip0 = state.x[:, -1]
    # the mass starts 2 cm off the tip, at rest: the spring is stretched
    aux0 = {"x": tip0 + jnp.array([0.02, 0.0, 0.0]), "v": jnp.zeros(3), "f": jnp.zeros(3)}

    def couple(mid, aux):
        # the mass at the substep's midpoint (it drifts with the rod, merged drifts)
        force = stiffness * (aux["x"] - mid.x[:, -1])  # on the rod's tip
        node_forces = jnp.zeros_like(mid.x).at[:, -1].set(force)
        scene = rod.Scene(params=params, dt=dt, loads=rod.Loads(node_forces=node_forces))
        return scene, {**aux, "f": force}

    def react(aux, kicked, info):
        v = aux["v"] - aux["f"] / mass * dt
        return {"x": aux["x"] + v * dt, "v": v, "f": aux["f"]}, None, None

    def momentum(s, aux):
        return jnp.sum(params.node_mass * s.v, axis=1) + mass * aux["v"]

    # (at rest, the mass's first half drift leaves it where it starts)
    got, aux = jax.jit(lambda s: rod.advance_coupled(s, aux0, None, N_SUB, dt, couple, react))(
        state
    )
    rod_momentum = jnp.sum(params.node_mass * got.v, axis=1)
    assert float(rm.norm(rod_momentum)) > 1e-4  # the spring did move the rod
    np.testing.assert_allclose(momentum(got, aux), momentum(state, aux0), atol=1e-14)
    assert not bool(got.blown_up)
