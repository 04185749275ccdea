"""The same scenario in jaxiil and in PyElastica 1.0 (skipped without the [bench] extra)."""

import jax.numpy as jnp
import numpy as np
import pytest

from jaxiil.rod import pyelastica_ref
from jaxiil.rod.boundary import base_at_rest
from jaxiil.rod.geometry import straight_rod
from jaxiil.rod.loads import tip_loads
from jaxiil.rod.step import Scene

from .conftest import RADIUS, RHO, run

pytestmark = pytest.mark.skipif(not pyelastica_ref.available(), reason="pyelastica not installed")

TOLERANCE = 0.01  # of the rod length


@pytest.mark.parametrize("torque", [[0.0, 0.02, 0.0], [0.03, 0.0, 0.01]])
def test_undamped_step_torque_matches_pyelastica_after_half_a_second(x64, torque):
    n, L, E = 20, 0.30, 1e6
    dt, steps = 1e-4, 5000
    ref = pyelastica_ref.ReferenceRod(n, L, RADIUS, RHO, E, E / 3, dt=dt, tip_torque=torque)
    ref.run(steps)
    params, state = straight_rod(n, L, RADIUS, RHO, E, E / 3)
    scene = Scene(
        params=params,
        dt=jnp.asarray(dt),
        base=base_at_rest(state),
        rigid_clamp=True,
        loads=tip_loads(state, torque=torque),
    )
    final, _, _ = run(scene, state, 10, steps // 10)
    tip_gap = np.linalg.norm(np.asarray(final.x[:, -1]) - ref.positions[:, -1])
    moved = np.linalg.norm(ref.positions[:, -1] - np.asarray(state.x[:, -1]))
    assert moved > 0.05 * L  # the torque did bend the rod substantially
    print(f"tip gap {tip_gap / L:.2e} L after a move of {moved / L:.2f} L")
    assert tip_gap < TOLERANCE * L
    # and the whole centreline, not just the tip
    assert np.max(np.linalg.norm(np.asarray(final.x) - ref.positions, axis=0)) < TOLERANCE * L
