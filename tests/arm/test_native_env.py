"""The env's fused CPU kernel (`step_batch(kernel="native")`, jaxiil.arm.native) against the
XLA path it mirrors.

The XLA `step_batch` is the reference (the code the env's physics tests validate, and itself
held to `vmap(step)` in test_step_batch.py); the kernel must reproduce it: to 1e-9 in float64
(a transcription error in any term of the servos, tendons, ground, object or PID shows up far
above that within a control step), and in float32 as close to the float64 run as the XLA
float32 run is. The scene makes every term act: the tendons pull (with channel friction), the
base moves, the arm rests on the ground (the base is low) and presses on the object, the
params differ per env, the batch (11) fills no block of lanes exactly (8 in float64, 16 in
float32), and one env's action is NaN.

Params and states are cast to float64 throughout for the float64 reference: the default
EnvParams keep some float32 leaves under x64, where the XLA path computes those terms in
float32 and the kernel in float64 (see jaxiil/arm/native/__init__.py).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxiil.arm import config as arm_config
from jaxiil.arm import env as arm_env
from jaxiil.arm import native
from tests.arm.helpers import with_object

pytestmark = pytest.mark.skipif(
    not native.available(), reason=f"fused kernel unavailable: {native.unavailable_reason()}"
)

CONFIG = {
    # the base lower than the arm is long: its tip rests (bent) on the ground
    "arm": {"n_elem": 10, "base_height": 0.29},
    "tendons": {"friction": 0.2},
    "task": {"dt": 2.0e-4, "task_time": 0.6, "lift_time": 0.2, "hold_time": 0.2},
}
B = 11
STEPS = 3
NAN_ENV = 4


def _cast(tree, dtype):
    def one(a):
        return a.astype(dtype) if jnp.issubdtype(a.dtype, jnp.floating) else a

    return jax.tree.map(one, tree)


def _actions():
    rng = np.random.default_rng(0)
    a = rng.uniform(-1.0, 1.0, (B, 4))
    # one tendon pulled, or the other, or neither (that arm stays on the ground)
    a[:, :2] = np.array([[1.0, -1.0], [-1.0, 1.0], [-1.0, -1.0]])[np.arange(B) % 3]
    a[NAN_ENV, 1] = np.nan
    return jnp.asarray(a, jnp.float32)


def _scene(env):
    """Per-env params (the object placed differently, env 0's pressed on the arm) and states."""
    params = env.default_params
    base_xy = np.asarray(params.base_start[:2])
    offsets = [[0.028 + 0.002 * (i % 3), 0.004 * (i % 2)] for i in range(B)]
    offsets[1] = [0.09, 0.05]  # one env with the object out of reach
    per_env = [with_object(params, radius=0.02, at=base_xy + xy) for xy in offsets]
    params = jax.tree.map(lambda *a: jnp.stack(a), *per_env)
    keys = jax.random.split(jax.random.PRNGKey(3), B)
    _, states = jax.vmap(env.reset)(keys, params)
    return params, states


def _rollout(env, params, states, actions, kernel):
    step = jax.jit(lambda k, s, a, p: env.step_batch(k, s, a, p, params_axis=0, kernel=kernel))
    outs = []
    for i in range(STEPS):
        keys = jax.random.split(jax.random.PRNGKey(10 + i), B)
        out = step(keys, states, actions, params)
        states = out[1]
        outs.append(out)
    return outs


@pytest.fixture(scope="module")
def float64_runs():
    with jax.enable_x64(True):
        env = arm_env.make_env(arm_config.from_dict(CONFIG))
        params, states = _scene(env)
        params, states = _cast(params, jnp.float64), _cast(states, jnp.float64)
        actions = _actions()
        xla = _rollout(env, params, states, actions, "xla")
        nat = _rollout(env, params, states, actions, "native")
        # the same with a finite action in the NaN env: the other envs must not change
        other = _rollout(env, params, states, actions.at[NAN_ENV, 1].set(0.7), "native")
        radius = float(env.config.arm.radius)
        return env, params, states, actions, xla, nat, other, radius


def _leaves(tree):
    flat, _ = jax.tree_util.tree_flatten_with_path(tree)
    return [(jax.tree_util.keystr(p), np.asarray(x)) for p, x in flat]


def test_float64_matches_the_xla_step_batch_with_every_term_acting(float64_runs):
    env, _, states, _, xla, nat, _, radius = float64_runs
    for out_x, out_n in zip(xla, nat, strict=True):
        for (path, a), (_, b) in zip(_leaves(out_x), _leaves(out_n), strict=True):
            assert a.shape == b.shape and a.dtype == b.dtype, path
            if a.dtype == bool or np.issubdtype(a.dtype, np.integer):
                np.testing.assert_array_equal(b, a, err_msg=path)
                continue
            finite = np.isfinite(a)
            np.testing.assert_array_equal(np.isfinite(b), finite, err_msg=path)
            scale = max(1.0, float(np.max(np.abs(a[finite])))) if finite.any() else 1.0
            np.testing.assert_allclose(
                np.where(finite, b, 0.0),
                np.where(finite, a, 0.0),
                rtol=0,
                atol=1e-9 * scale,
                err_msg=path,
            )
    # every term acted: the comparison covers it
    info = [o[5] for o in xla]
    assert any(bool(np.any(i["contact"][0])) for i in info), "env 0 never touched the object"
    assert not any(bool(np.any(i["contact"][1])) for i in info), "env 1's object is in reach"
    assert float(np.max(info[-1]["tension"])) > 1.0, "no tendon pulled"
    moved = np.abs(np.asarray(info[-1]["base_position"]) - np.asarray(states.base.position))
    assert float(np.max(moved[:, :2])) > 1e-3, "the base did not move"
    # a node lower than the arm's radius is pressed into the ground (contact.plane_contact)
    lowest = [float(np.min(np.asarray(o[1].rod.x)[:, 2])) for o in xla]
    assert max(lowest) < radius, "no ground contact"
    assert not any(bool(np.any(i["blowup"])) for i in info)
    assert all(int(i["nan_action"][NAN_ENV]) == 1 for i in info)


def test_a_nan_action_in_one_env_leaves_the_others_untouched(float64_runs):
    _, _, _, _, _, nat, other, _ = float64_runs
    keep = np.arange(B) != NAN_ENV
    for out_n, out_o in zip(nat, other, strict=True):
        for (path, a), (_, b) in zip(_leaves(out_n[1]), _leaves(out_o[1]), strict=True):
            np.testing.assert_array_equal(a[keep], b[keep], err_msg=path)
        # and the NaN env ran (its action cleaned to 0, not 0.7: it differs)
        assert not np.array_equal(out_n[1].spool_target[NAN_ENV], out_o[1].spool_target[NAN_ENV])
        assert np.all(np.isfinite(np.asarray(out_n[1].rod.x)))


def test_float32_is_as_close_to_float64_as_the_xla_float32_run(float64_runs):
    env64, params64, states64, actions, xla64, _, _, _ = float64_runs
    env = arm_env.make_env(arm_config.from_dict(CONFIG))
    params, states = _cast(params64, jnp.float32), _cast(states64, jnp.float32)
    xla = _rollout(env, params, states, actions, "xla")
    nat = _rollout(env, params, states, actions, "native")
    for out64, out_x, out_n in zip(xla64, xla, nat, strict=True):
        for name in ("x", "v"):
            truth = np.asarray(getattr(out64[1].rod, name))
            err_x = np.max(np.abs(np.asarray(getattr(out_x[1].rod, name)) - truth))
            err_n = np.max(np.abs(np.asarray(getattr(out_n[1].rod, name)) - truth))
            assert err_n < max(10.0 * err_x, 1e-6 * np.max(np.abs(truth))), (name, err_n, err_x)
        truth = np.asarray(out64[1].obj.position)
        err_x = np.max(np.abs(np.asarray(out_x[1].obj.position) - truth))
        err_n = np.max(np.abs(np.asarray(out_n[1].obj.position) - truth))
        assert err_n < max(10.0 * err_x, 1e-7), ("object", err_n, err_x)


def test_kernel_choice():
    assert arm_env.resolve_kernel("auto") == "native"  # available here (else skipped)
    assert arm_env.resolve_kernel("xla") == "xla"
    with pytest.raises(ValueError, match="kernel"):
        arm_env.resolve_kernel("fast")


def test_gradient_of_a_chunk_matches_finite_differences_of_the_kernel(float64_runs):
    env, params, states, actions, *_ = float64_runs
    with jax.enable_x64(True):
        states, rod_params, _ = jax.vmap(env._prepare)(params, states, jnp.nan_to_num(actions))
        zeros = jnp.zeros((B, env.n_elem))
        acc = arm_env._Acc(v_sum=jnp.zeros((B, 3)), v_sq=jnp.zeros(B), f_sum=zeros, f_max=zeros)
        c0 = arm_env._Coupled(
            base=states.base,
            base_next=states.base,
            spool=states.spool,
            tension=states.tension,
            channel=states.channel,
            obj=states.obj,
            acc=acc,
        )
        minor = arm_env._to_minor
        p, rp, held = minor(params), minor(rod_params), minor(arm_env._held(states))
        rod0, c0 = minor(states.rod), minor(c0)

        def tip_height(pull):
            # the tips' mean height after one chunk, as the tendon stiffness is scaled
            scaled = held.replace(tendon_stiffness=held.tendon_stiffness * pull)
            return jnp.mean(native.chunk(env, p, rp, scaled, rod0, c0)[0].x[2, -1])

        # the backward pass is the XLA chunk's (custom_vjp); the truth, the kernel's forward
        grad = float(jax.jit(jax.grad(tip_height))(1.0))
        forward = jax.jit(tip_height)
        h = 1e-4
        fd = (float(forward(1.0 + h)) - float(forward(1.0 - h))) / (2 * h)
    assert abs(grad) > 1e-6, "the scaled tendons moved nothing"
    np.testing.assert_allclose(grad, fd, rtol=1e-5)
