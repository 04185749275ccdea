"""The rollout's batched path (`step_batch`, the rod batch-minor) records what the per-episode
path (`vmap` of one episode's scan) records: the same resets, keys, placements and outputs, in
float64 to round-off (the two differ only in memory layout)."""

from __future__ import annotations

import jax
import numpy as np

from jaxiil.analysis import rollout as ro
from jaxiil.arm import config as arm_config
from jaxiil.arm import env as arm_env

CONFIG = {
    "arm": {"n_elem": 8},
    "task": {"dt": 2.5e-4, "task_time": 0.6, "lift_time": 0.2, "hold_time": 0.2},
}


def test_batched_episodes_equal_the_vmapped_episode_scan():
    with jax.enable_x64(True):
        env = arm_env.make_env(arm_config.from_dict(CONFIG))
        params = env.default_params
        policy = ro.raster_scan(env)
        # cells close to the arm's foot, so some episodes touch their object
        pl = ro.grid_placements((-0.06, 0.06, -0.06, 0.06), (2, 1), 2, (0.03, 0.03), (0.1, 0.1))
        n = 4
        # the XLA path (the fused kernel rounds the float32 outputs a few ulps differently;
        # tests/arm/test_native_env.py holds it to the XLA path before that cast)
        batched = jax.jit(lambda pp, p: ro._episodes(env, params, policy, n, pp, p, "xla"))(
            None, pl
        )
        one = lambda p: ro._episode(env, params, policy, n, None, p)  # noqa: E731
        vmapped = jax.jit(jax.vmap(one))(pl)
        assert batched.keys() == vmapped.keys()
        for name in vmapped:
            a, b = np.asarray(vmapped[name]), np.asarray(batched[name])
            assert a.shape == b.shape, name
            np.testing.assert_allclose(b, a, rtol=0, atol=1e-9, err_msg=name)
        assert np.asarray(vmapped["valid"]).all()
