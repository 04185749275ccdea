"""Gradients through the simulation against central finite differences, and their memory."""

import jax
import jax.numpy as jnp
import numpy as np

from jaxiil.rod.boundary import base_at_rest
from jaxiil.rod.geometry import straight_rod
from jaxiil.rod.loads import tip_loads
from jaxiil.rod.step import Scene, simulate


def tip_after(E, force, n_saves=10, save_every=100):
    params, state = straight_rod(10, 0.3, 0.012, 1100.0, E, E / 3, damping=1.0)
    scene = Scene(
        params=params,
        dt=jnp.asarray(1e-4),
        base=base_at_rest(state),
        loads=tip_loads(state, force=force, torque=[1e-3, 0.0, 0.0]),
    )
    final, _, _ = simulate(scene, state, n_saves, save_every)
    return final.x[:, -1]


def test_gradient_of_tip_wrt_youngs_modulus_and_tip_force_matches_finite_differences(x64):
    E0 = jnp.asarray(1e6)
    f0 = jnp.asarray([0.02, -0.01, 0.0])
    # reverse mode, one backward pass per tip component
    dE, df = jax.jit(jax.jacrev(tip_after, argnums=(0, 1)))(E0, f0)
    f = jax.jit(tip_after)
    hE = 1e-3 * 1e6
    fdE = (f(E0 + hE, f0) - f(E0 - hE, f0)) / (2 * hE)
    np.testing.assert_allclose(np.asarray(dE), np.asarray(fdE), rtol=1e-4, atol=1e-14)
    assert np.max(np.abs(np.asarray(dE))) > 0
    for j in range(3):
        h = 1e-4
        step = jnp.zeros(3).at[j].set(h)
        fd = (f(E0, f0 + step) - f(E0, f0 - step)) / (2 * h)
        np.testing.assert_allclose(np.asarray(df[:, j]), np.asarray(fd), rtol=1e-4, atol=1e-10)


def test_gradients_are_finite_through_contact():
    from jaxiil.rod.types import Planes, default_contact

    def loss(E):
        params, state = straight_rod(
            10, 0.3, 0.012, 1100.0, E, E / 3, direction=(1, 0, 0), normal=(0, 0, 1), damping=1.0
        )
        ground = Planes(
            point=jnp.asarray([[0.0], [0.0], [-0.05]]),
            normal=jnp.asarray([[0.0], [0.0], [1.0]]),
            friction=jnp.asarray([0.5]),
        )
        scene = Scene(
            params=params,
            dt=jnp.asarray(1e-4),
            base=base_at_rest(state),
            planes=ground,
            contact=default_contact(),
        )
        final, _, _ = simulate(scene, state, 10, 100)
        return final.x[2, -1]

    g = jax.jit(jax.grad(loss))(jnp.asarray(1e5))
    assert np.isfinite(float(g)) and float(g) != 0.0


def test_gradient_memory_grows_sublinearly_with_the_number_of_substeps():
    def temp_bytes(n_saves, save_every):
        fn = jax.jit(jax.grad(lambda E: tip_after(E, jnp.zeros(3), n_saves, save_every)[0]))
        stats = fn.lower(jnp.asarray(1e6)).compile().memory_analysis()
        return stats.temp_size_in_bytes

    short = temp_bytes(10, 100)  # 1,000 substeps
    long = temp_bytes(100, 100)  # 10,000 substeps
    # O(n_saves + save_every) states: 10x the substeps must cost far less than 10x the memory
    assert long < 3 * short
