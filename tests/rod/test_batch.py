"""A heterogeneous batch equals its members run alone, and a blow-up stays where it is."""

import jax
import jax.numpy as jnp
import numpy as np

from jaxiil.rod.boundary import base_at_rest
from jaxiil.rod.geometry import straight_rod
from jaxiil.rod.loads import tip_loads
from jaxiil.rod.step import Scene
from jaxiil.rod.types import stack_trees, unstack_tree

from .conftest import run

MEMBERS = [  # length, E, density, damping, tip torque
    (0.30, 1.0e6, 1100.0, 1.0, 2e-3),
    (0.25, 2.0e6, 1300.0, 0.0, -1e-3),
    (0.35, 0.7e6, 900.0, 5.0, 3e-3),
]


def scene_of(length, E, rho, nu, torque):
    params, state = straight_rod(20, length, 0.012, rho, E, E / 3, damping=nu)
    scene = Scene(
        params=params,
        dt=jnp.asarray(1e-4),
        base=base_at_rest(state),
        loads=tip_loads(state, torque=[torque, 0.0, 0.0]),
    )
    return scene, state


def test_batch_minor_stack_equals_single_runs():
    singles = [scene_of(*m) for m in MEMBERS]
    scene_b = stack_trees([s for s, _ in singles])
    state_b = stack_trees([st for _, st in singles])
    final_b, _, _ = run(scene_b, state_b, 5, 200)
    assert final_b.x.shape == (3, 21, 3)
    for i, (scene, state) in enumerate(singles):
        final, _, _ = run(scene, state, 5, 200)
        np.testing.assert_allclose(
            np.asarray(unstack_tree(final_b, i).x), np.asarray(final.x), atol=1e-6
        )


def test_vmap_over_env_axis_equals_single_runs():
    singles = [scene_of(*m) for m in MEMBERS]
    scene_b = stack_trees([s for s, _ in singles], axis=0)
    state_b = stack_trees([st for _, st in singles], axis=0)
    final_b, _, _ = jax.jit(jax.vmap(lambda sc, st: run(sc, st, 5, 200)))(scene_b, state_b)
    for i, (scene, state) in enumerate(singles):
        final, _, _ = run(scene, state, 5, 200)
        np.testing.assert_allclose(np.asarray(final_b.x[i]), np.asarray(final.x), atol=1e-6)


def test_blow_up_is_flagged_per_rod_and_does_not_spread():
    good, state_good = scene_of(*MEMBERS[0])
    bad, state_bad = scene_of(*MEMBERS[1])
    # a substep far beyond the stable limit blows the second rod up within a few steps
    bad = bad.replace(dt=jnp.asarray(3e-3))
    scene_b = stack_trees([good, bad])
    state_b = stack_trees([state_good, state_bad])
    final_b, saved, _ = run(scene_b, state_b, 5, 200)
    assert not bool(final_b.blown_up[0]) and bool(final_b.blown_up[1])
    assert np.all(np.isfinite(np.asarray(final_b.x)))
    final_good, _, _ = run(good, state_good, 5, 200)
    np.testing.assert_allclose(np.asarray(final_b.x[..., 0]), np.asarray(final_good.x), atol=1e-6)
