"""The compiled loop: no recompiles, one program for every iteration, one evaluation for both
stages, and the same run with the envs sharded over devices."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from functools import partial
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxiil.agents import checkpoint, program
from jaxiil.agents.envs import make_env
from jaxiil.agents.train import (
    LearnerState,
    collect,
    collect_sequences,
    compiled,
    compiled_evaluation,
    init_collector,
    init_state,
    make_context,
)

from .conftest import make_cfg

REPO = Path(__file__).resolve().parents[2]


def test_iterations_and_resumes_do_not_recompile(tmp_path):
    cfg = make_cfg()
    env = make_env(cfg.env.name, cfg.env.kwargs)
    ctx, fns = compiled(cfg, env, "exploration")
    state = program._shard(init_state(ctx, jax.random.key(0)), cfg)  # as the program does
    it = fns["iterate"]
    warm, train = (np.asarray(True), np.asarray(False)), (np.asarray(False), np.asarray(True))
    for _ in range(cfg.loop.warmup_iters):
        state, _ = it(state, *warm)
    state, _ = it(state, *train)
    # other tests of this worker may share the compiled functions: count from here
    size = it._cache_size()
    ckpt = checkpoint.Checkpointer(tmp_path, 1)
    ckpt.save(1, state, state.learner.actor_params)
    for _ in range(2):
        state, _ = it(state, *train)
    restored, _ = it(ckpt.restore(1, state), *train)
    assert it._cache_size() == size
    assert int(state.learner.updates) == 3 * cfg.loop.updates_per_iter
    assert (
        int(state.env_steps)
        == (cfg.loop.warmup_iters + 3) * cfg.loop.num_envs * cfg.loop.steps_per_iter
    )
    assert int(restored.iteration) == cfg.loop.warmup_iters + 2
    # a second run of the same (traced) config reuses the compiled functions
    assert compiled(make_cfg(seed=5, loop={"exploration_iters": 99}), env, "exploration")[1] is fns


def _same(a, b, exact=True):
    la, lb = jax.tree.leaves(a), jax.tree.leaves(b)
    assert len(la) == len(lb)
    for x, y in zip(la, lb, strict=True):
        if jax.dtypes.issubdtype(x.dtype, jax.dtypes.prng_key):
            x, y = jax.random.key_data(x), jax.random.key_data(y)
        if exact or not np.issubdtype(np.asarray(x).dtype, np.floating):
            np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
        else:  # one unit in the last place: XLA fuses the loops differently
            np.testing.assert_allclose(np.asarray(x), np.asarray(y), rtol=1e-6, atol=1e-6)


def test_one_program_runs_warm_up_and_training_as_the_separate_ones(tiny_cfg):
    cfg = tiny_cfg()
    env = make_env(cfg.env.name, cfg.env.kwargs)
    ctx, fns = compiled(cfg, env, "iil")
    state = init_state(ctx, jax.random.key(0), ctx.nets.init_actor(jax.random.key(1)))
    for _ in range(2):  # a buffer to learn from
        state, _ = fns["warmup_step"](state)
    cases = (
        (True, False, "warmup_step"),
        (False, False, "policy_warmup_step"),
        (False, True, "train_step"),
    )
    sizes = []
    for random_actions, learn, separate in cases:
        got, got_m = fns["iterate"](state, np.asarray(random_actions), np.asarray(learn))
        sizes.append(fns["iterate"]._cache_size())  # (other tests may share the program)
        want, want_m = fns[separate](state)
        _same(got, want)
        for k, v in got_m.items():
            if k in want_m:  # sums over envs: rounded as XLA fuses them (one ulp apart)
                np.testing.assert_allclose(v, want_m[k], rtol=1e-6, err_msg=k)
            else:  # the update metrics of an iteration that learns nothing
                assert not learn and np.isnan(v), k
        assert set(want_m) <= set(got_m)
    assert sizes[0] == sizes[-1]  # one compile for the three kinds of iteration


def test_one_scan_collects_what_two_collections_did(tiny_cfg):
    """An iteration's T steps in one scan: the sequences, tail and stored states of a
    collection of T - burn_in steps followed by one of burn_in steps (earlier versions)."""
    cfg = tiny_cfg()
    burn, steps = cfg.replay.burn_in, cfg.loop.steps_per_iter
    env = make_env(cfg.env.name, cfg.env.kwargs)
    ctx, _ = compiled(cfg, env, "exploration")
    state = init_state(ctx, jax.random.key(0))
    key = jax.random.key(7)

    def two(state, key):
        k1, k2 = jax.random.split(key)
        learner, ref = state.learner, state.reference_params
        col, first, s1 = collect(ctx, learner, ref, state.collector, k1, steps - burn, "random")
        mid = col.carry
        col, last, s2 = collect(ctx, learner, ref, col, k2, burn, "random")
        return col, first, last, mid, s1 + s2

    for _ in range(2):  # the second iteration starts from a real tail and stored state
        one, stats = jax.jit(partial(collect_sequences, ctx), static_argnums=2)(
            state, key, "random"
        )
        col, first, last, mid, stats2 = jax.jit(two)(state, key)
        swap = lambda t: jax.tree.map(lambda x: jnp.swapaxes(x, 0, 1), t)  # noqa: E731
        _same(one.collector.tail, swap(last))
        _same(one.collector.tail_state, mid, exact=False)
        _same(one.collector.carry, col.carry, exact=False)
        _same(one.collector.env_state, col.env_state)
        _same(stats, stats2)
        n, pos = cfg.loop.num_envs, int(one.buffer.insert_pos)
        newest = jax.tree.map(lambda x, n=n, pos=pos: x[pos - n : pos], one.buffer.data)
        expected = jax.tree.map(
            lambda *x: jnp.concatenate(x, axis=1), state.collector.tail, swap(first), swap(last)
        )
        _same(newest, expected)
        state, key = one, jax.random.fold_in(key, 1)


def test_both_stages_share_one_evaluation_and_report_their_own_return():
    # the point mass: its exploration reward (new cells) is not its grasp reward (distance)
    cfg = make_cfg(env={"name": "point_mass", "max_steps": 6}, loop={"eval_steps": 8})
    env = make_env(cfg.env.name, cfg.env.kwargs)
    shared = compiled_evaluation(cfg, env)
    params = compiled(cfg, env, "exploration")[0].nets.init_actor(jax.random.key(3))
    key = jax.random.key(4)
    returns = {}
    for stage in ("exploration", "iil"):
        ctx, fns = compiled(cfg, env, stage)
        got = jax.device_get(fns["evaluate"](params, key))

        def own(params, key, ctx=ctx):  # what the evaluation of a stage used to compile
            k_env, k_run = jax.random.split(key)
            col = init_collector(ctx, k_env, cfg.loop.eval_envs)
            learner = LearnerState(params, None, None, None, None, None, None, None)
            return collect(ctx, learner, None, col, k_run, cfg.loop.eval_steps, "deterministic")[2]

        stats = jax.device_get(jax.jit(own)(params, key))
        assert got["episodes"] == stats.episodes > 0
        np.testing.assert_array_equal(got["return"], stats.return_sum / stats.episodes)
        np.testing.assert_array_equal(got["coverage"], stats.coverage / stats.episodes)
        returns[stage] = got["return"]
    assert returns["exploration"] != returns["iil"]
    assert shared._cache_size() == 1  # compiled once, for both stages


_SHARDED = r"""
import json, sys
import jax
sys.path.insert(0, sys.argv[1])
from conftest import make_cfg
from jaxiil.agents import program
from jaxiil.agents import checkpoint, program
from jaxiil.agents.envs import make_env
from jaxiil.agents.train import compiled, init_state
out = {}
for shard in (False, True):
    cfg = make_cfg(loop={"shard_envs": shard, "exploration_iters": 4})
    env = make_env(cfg.env.name, cfg.env.kwargs)
    ctx, fns = compiled(cfg, env, "exploration")
    state = program._shard(init_state(ctx, jax.random.key(0)), cfg)
    for i in range(4):
        state, m = fns["warmup_step" if i < cfg.loop.warmup_iters else "train_step"](state)
    out[str(shard)] = {"devices": len(state.collector.obs.sharding.device_set),
                       "critic_loss": float(m["critic_loss"]),
                       "actor": [float(x.sum())
                                 for x in jax.tree.leaves(state.learner.actor_params)]}
print(json.dumps(out))
"""


@pytest.mark.slow
def test_envs_sharded_over_two_devices_give_the_same_run(tmp_path):
    env = {
        **os.environ,
        "XLA_FLAGS": "--xla_force_host_platform_device_count=2",
        "JAX_PLATFORMS": "cpu",
    }
    proc = subprocess.run(
        [sys.executable, "-c", _SHARDED, str(Path(__file__).parent)],
        cwd=REPO,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert out["False"]["devices"] == 1 and out["True"]["devices"] == 2
    np.testing.assert_allclose(out["True"]["critic_loss"], out["False"]["critic_loss"], rtol=1e-4)
    np.testing.assert_allclose(out["True"]["actor"], out["False"]["actor"], rtol=1e-4, atol=1e-5)


class _WithBatchedStep:
    """A toy env with a batched `step_batch` (as the arm has), counting its traces."""

    def __init__(self, env):
        self.env, self.traces = env, 0

    def __getattr__(self, name):
        return getattr(self.env, name)

    def step(self, key, state, action, params):
        return self.env.step(key, state, action, params)

    def step_batch(self, keys, states, actions, params):
        self.traces += 1
        return jax.vmap(self.env.step, in_axes=(0, 0, 0, None))(keys, states, actions, params)


class _Forwarding:
    """A wrapper with its own step that forwards other attributes (step_batch too) inward."""

    def __init__(self, env):
        self.env = env

    def __getattr__(self, name):
        return getattr(self.env, name)

    def step(self, key, state, action, params):
        obs, state, reward, terminated, truncated, info = self.env.step(key, state, action, params)
        info = {**info, "reward_exploration": info["reward_exploration"] + 1.0}
        return obs, state, reward, terminated, truncated, info


def test_collection_steps_an_env_through_its_own_batched_step(tiny_cfg):
    cfg = tiny_cfg()
    plain = make_env(cfg.env.name, cfg.env.kwargs)
    batched = _WithBatchedStep(plain)
    runs = []
    for env in (plain, batched, _Forwarding(batched)):
        ctx = make_context(cfg, env, "exploration")
        state = init_state(ctx, jax.random.key(0))
        collect_fn = jax.jit(partial(collect_sequences, ctx), static_argnums=2)
        runs.append(collect_fn(state, jax.random.key(1), "random")[0])
    assert batched.traces == 1  # one trace of the scan body: the batched step, not vmap
    _same(runs[0], runs[1])
    # the wrapper's own step ran (not the inner batched one): its rewards are shifted by one
    rewards = [r.buffer.data.reward_exploration[: cfg.loop.num_envs, -4:] for r in runs]
    np.testing.assert_allclose(rewards[2], rewards[0] + 1.0)


def test_exploration_share_counted_in_env_steps_follows_the_collection():
    # 16 envs x 8 steps = 128 env steps an iteration; the share falls 1 -> 0 over 512 of them
    cfg = make_cfg(iil={"decay_updates": None, "decay_env_steps": 512})
    env = make_env(cfg.env.name, cfg.env.kwargs)
    ctx, fns = compiled(cfg, env, "iil")
    state = init_state(ctx, jax.random.key(0), ctx.nets.init_actor(jax.random.key(1)))
    for _ in range(cfg.loop.warmup_iters):  # the warm-up's env steps count too
        state, _ = fns["warmup_step"](state)
    shares = []
    for _ in range(3):
        state, metrics = fns["train_step"](state)
        # the updates of an iteration follow its collection: env steps 384, 512, 640
        shares.append(float(metrics["exploration_share"]))
        assert int(state.env_steps) == 128 * (cfg.loop.warmup_iters + len(shares))
    np.testing.assert_allclose(shares, [0.25, 0.0, 0.0], atol=1e-6)
    # counted in updates (12 made), the share would still be 1 - 11.5/16 in the third iteration
    assert int(state.learner.updates) == 3 * cfg.loop.updates_per_iter
