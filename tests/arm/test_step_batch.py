"""`BlindGraspEnv.step_batch` (the rod batch-minor, the env's side vmapped) against
`jax.vmap(step)`: the same physics in another memory layout, so in float64 the two agree to
round-off, with contact, channel friction, the raw IMU stream and per-env parameters."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxiil.arm import config as arm_config
from jaxiil.arm import env as arm_env
from tests.arm.helpers import with_object

CONFIG = {
    "arm": {"n_elem": 10},
    "tendons": {"friction": 0.2},
    "sensors": {"raw": True},
    "task": {"dt": 2.0e-4, "task_time": 0.4, "lift_time": 0.2, "hold_time": 0.2},
}
B = 3
STEPS = 3


def _leaves_with_paths(tree):
    flat, _ = jax.tree_util.tree_flatten_with_path(tree)
    return [(jax.tree_util.keystr(p), np.asarray(x, np.float64)) for p, x in flat]


@pytest.mark.parametrize("params_axis", [None, 0])
def test_step_batch_equals_vmapped_step_in_float64(params_axis):
    with jax.enable_x64(True):
        cfg = arm_config.from_dict(CONFIG)
        env = arm_env.make_env(cfg)
        params = env.default_params
        base_xy = np.asarray(params.base_start[:2])
        if params_axis == 0:
            # env 0 has the object pressed against the hanging arm (contact from the start),
            # the others have it elsewhere: per-env parameters that really differ
            at = [base_xy + [0.028, 0.0], base_xy + [0.08, 0.05], base_xy + [-0.06, 0.07]]
            per_env = [with_object(params, radius=0.02, at=xy) for xy in at]
            params = jax.tree.map(lambda *a: jnp.stack(a), *per_env)
        else:
            params = with_object(params, radius=0.02, at=base_xy + [0.028, 0.0])
        keys = jax.random.split(jax.random.PRNGKey(3), B)
        _, states = jax.vmap(env.reset, in_axes=(0, params_axis))(keys, params)
        vstep = jax.jit(jax.vmap(env.step, in_axes=(0, 0, 0, params_axis)))
        # shared params: three blocks of one env (lax.map over blocks); per-env: one block
        block = 1 if params_axis is None else None
        bstep = jax.jit(lambda k, s, a, p: env.step_batch(k, s, a, p, params_axis, block))
        actions = jnp.array([[1.0, -1.0, 0.5, 0.0], [-1.0, 1.0, 0.0, -0.5], [0.3, 0.8, -1.0, 1.0]])
        s_v = s_b = states
        touched = False
        for i in range(STEPS):
            k = jax.random.split(jax.random.PRNGKey(10 + i), B)
            out_v = vstep(k, s_v, actions, params)
            out_b = bstep(k, s_b, actions, params)
            s_v, s_b = out_v[1], out_b[1]
            touched |= bool(np.any(out_v[5]["contact"][0]))
            for (path, a), (_, b) in zip(
                _leaves_with_paths(out_v), _leaves_with_paths(out_b), strict=True
            ):
                scale = max(1.0, float(np.max(np.abs(a)))) if a.size else 1.0
                assert a.shape == b.shape, path
                np.testing.assert_allclose(b, a, rtol=0, atol=1e-9 * scale, err_msg=path)
        assert touched, "the test's object never touched the arm"
        assert out_v[5]["imu_raw"].shape == (B, cfg.task.samples_per_step, 4, 6)


def test_step_batch_rejects_a_bad_params_axis_and_a_nan_action():
    env = arm_env.make_env(arm_config.from_dict(CONFIG))
    params = env.default_params
    keys = jax.random.split(jax.random.PRNGKey(0), 2)
    _, states = jax.vmap(env.reset, in_axes=(0, None))(keys, params)
    with pytest.raises(ValueError, match="params_axis"):
        env.step_batch(keys, states, jnp.zeros((2, 4)), params, params_axis=1)
    with pytest.raises(ValueError, match="block"):
        env.step_batch(keys, states, jnp.zeros((2, 4)), params, block=0)
    with pytest.raises(ValueError, match="non-finite"):
        env.step_batch(keys, states, jnp.array([[0.0] * 4, [np.nan, 0, 0, 0]]), params)
