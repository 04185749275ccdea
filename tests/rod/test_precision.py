"""float32 against float64, and orthonormal directors over a million float32 substeps."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxiil.rod import math as rm
from jaxiil.rod.boundary import base_at_rest
from jaxiil.rod.geometry import straight_rod
from jaxiil.rod.loads import tip_loads
from jaxiil.rod.step import Scene, advance
from jaxiil.rod.types import Cylinders, default_contact

from .conftest import RADIUS, RHO, run

L = 0.30


def benchmark_scene(kind: str):
    """The benchmark's reference arm: hanging and damped, with a tip torque or a cylinder."""
    params, state = straight_rod(20, L, RADIUS, RHO, 1e6, 1e6 / 3, damping=2.0)
    scene = Scene(params=params, dt=jnp.asarray(1e-4), base=base_at_rest(state))
    if kind == "torque":
        scene = scene.replace(loads=tip_loads(state, torque=[0.02, 0.0, 0.005]))
    if kind == "contact":
        # a tip torque swings the arm into a fixed vertical cylinder
        cyl = Cylinders(
            center=jnp.asarray([[0.05], [0.0], [-0.2]]),
            axis=jnp.asarray([[0.0], [0.0], [1.0]]),
            radius=jnp.asarray([0.03]),
            half_length=jnp.asarray([0.1]),
            friction=jnp.asarray([0.5]),
            velocity=jnp.zeros((3, 1)),
            omega=jnp.zeros((3, 1)),
        )
        scene = scene.replace(
            loads=tip_loads(state, torque=[0.0, -0.05, 0.0]),
            cylinders=cyl,
            contact=default_contact(),
        )
    return scene, state


@pytest.mark.parametrize("kind", ["hanging", "torque", "contact"])
def test_float32_and_float64_trajectories_agree_to_1e3_of_the_length(kind):
    scene32, state32 = benchmark_scene(kind)
    _, saved32, forces32 = run(scene32, state32, 20, 500)  # 1 s
    with jax.enable_x64(True):
        scene64, state64 = jax.tree.map(
            lambda a: jnp.asarray(a, jnp.float64) if jnp.issubdtype(a.dtype, jnp.floating) else a,
            benchmark_scene(kind),
        )
        assert scene64.params.rest_lengths.dtype == jnp.float64
        _, saved64, forces64 = run(scene64, state64, 20, 500)
        x64 = np.asarray(saved64.x)
    gap = np.max(np.linalg.norm(np.asarray(saved32.x, np.float64) - x64, axis=1))
    assert gap < 1e-3 * L
    if kind == "contact":
        assert np.max(np.abs(np.asarray(forces64))) > 0.01  # it did touch


@pytest.mark.slow
def test_directors_stay_orthonormal_over_a_million_float32_substeps():
    scene, state = benchmark_scene("torque")
    step = jax.jit(lambda sc, st: advance(sc, st, 10_000)[0])
    for _ in range(100):
        state = step(scene, state)
    assert state.Q.dtype == jnp.float32 and float(state.t) == pytest.approx(100.0, rel=1e-4)
    assert float(jnp.max(rm.orthonormality_error(state.Q))) < 1e-5
