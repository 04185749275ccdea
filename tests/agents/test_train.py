"""The compiled loop: no recompiles, and the same run with the envs sharded over devices."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import jax
import numpy as np
import pytest

from jaxiil.agents import checkpoint, program
from jaxiil.agents.envs import make_env
from jaxiil.agents.train import compiled, init_state

from .conftest import make_cfg

REPO = Path(__file__).resolve().parents[2]


def test_iterations_and_resumes_do_not_recompile(tmp_path):
    cfg = make_cfg()
    env = make_env(cfg.env.name, cfg.env.kwargs)
    ctx, fns = compiled(cfg, env, "exploration")
    state = program._shard(init_state(ctx, jax.random.key(0)), cfg)  # as the program does
    for _ in range(cfg.loop.warmup_iters):
        state, _ = fns["warmup_step"](state)
    state, _ = fns["train_step"](state)
    # other tests of this worker may share the compiled functions: count from here
    sizes = fns["warmup_step"]._cache_size(), fns["train_step"]._cache_size()
    ckpt = checkpoint.Checkpointer(tmp_path, 1)
    ckpt.save(1, state, state.learner.actor_params)
    for _ in range(2):
        state, _ = fns["train_step"](state)
    restored, _ = fns["train_step"](ckpt.restore(1, state))
    assert (fns["warmup_step"]._cache_size(), fns["train_step"]._cache_size()) == sizes
    assert int(state.learner.updates) == 3 * cfg.loop.updates_per_iter
    assert int(state.env_steps) == (cfg.loop.warmup_iters + 3) * cfg.loop.num_envs * \
        cfg.loop.steps_per_iter
    assert int(restored.iteration) == cfg.loop.warmup_iters + 2
    # a second run of the same (traced) config reuses the compiled functions
    assert compiled(make_cfg(seed=5, loop={"exploration_iters": 99}), env, "exploration")[1] is fns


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
    env = {**os.environ, "XLA_FLAGS": "--xla_force_host_platform_device_count=2",
           "JAX_PLATFORMS": "cpu"}
    proc = subprocess.run([sys.executable, "-c", _SHARDED, str(Path(__file__).parent)],
                          cwd=REPO, env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert out["False"]["devices"] == 1 and out["True"]["devices"] == 2
    np.testing.assert_allclose(out["True"]["critic_loss"], out["False"]["critic_loss"], rtol=1e-4)
    np.testing.assert_allclose(out["True"]["actor"], out["False"]["actor"], rtol=1e-4, atol=1e-5)
