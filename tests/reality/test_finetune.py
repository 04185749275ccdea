"""Fine-tuning: a trained run continues behind a frozen mapper in a stand-in "reality".

The stand-in (`Delayed`) shows the memory task's observations one control step late and
mirrored, a planted sensing gap whose truth is known. The checks: fine-tuning restores the run's
exact learner (so it starts from the checkpoint's exact actions), keeps the architecture and
moves the weights; the mapper sits in front of every observation and restarts with each episode.
"""

from __future__ import annotations

import json
import shutil
from dataclasses import dataclass
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from flax import struct

from jaxiil.agents import distributions, program
from jaxiil.agents.checkpoint import restore_actor
from jaxiil.agents.envs import make_env
from jaxiil.agents.networks import Networks
from jaxiil.errors import InputError
from jaxiil.reality import finetune as ft
from jaxiil.reality import mapper as mp
from jaxiil.reality.adapt_env import MappedEnv

from ..agents.conftest import make_cfg


@struct.dataclass
class DelayedState:
    inner: Any
    last: jax.Array  # the observation the sensor reports next


@dataclass(frozen=True)
class Delayed:
    """`inner` observed one control step late and mirrored (obs -> -obs)."""

    inner: Any

    observation_size = property(lambda self: self.inner.observation_size)
    action_size = property(lambda self: self.inner.action_size)
    default_params = property(lambda self: self.inner.default_params)

    def reset(self, key, params):
        obs, state = self.inner.reset(key, params)
        return -obs, DelayedState(state, obs)

    def step(self, key, state, action, params):
        obs, inner, r, term, trunc, info = self.inner.step(key, state.inner, action, params)
        end = term | trunc
        # the sensor reports the previous true observation; a new episode's first one at once
        seen = jnp.where(end, -obs, -state.last)
        info = {**info, "terminal_obs": -state.last}
        # next report: the true observation now (pre-reset and post-reset coincide unless end,
        # and after an end it is the new episode's first)
        return seen, DelayedState(inner, obs), r, term, trunc, info


@pytest.fixture(scope="module")
def trained_run(tmp_path_factory):
    run = tmp_path_factory.mktemp("ft") / "run"
    program.train(make_cfg(loop={"exploration_iters": 3, "iil_iters": 3}), run)
    return run


def _det_actions(nets, params, obs):
    def step(h, o):
        h, (mean, _) = nets.actor_step(params, h, nets.policy_input(o[None], jnp.zeros((1, 1))))
        return h, distributions.mode(mean)[0]

    return np.asarray(jax.lax.scan(step, nets.zero_state((1,)).actor, obs)[1])


def test_restore_learner_is_the_checkpoint(trained_run):
    cfg, stage, learner, reference, step = ft.restore_learner(trained_run)
    assert stage == "iil" and step == 3 and int(learner.updates) == 4
    actor, _ = restore_actor(trained_run / "iil/checkpoints")
    for a, b in zip(jax.tree.leaves(actor), jax.tree.leaves(learner.actor_params), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    ref, _ = restore_actor(trained_run / "exploration/checkpoints")
    for a, b in zip(jax.tree.leaves(ref), jax.tree.leaves(reference), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_restore_learner_of_a_guided_run(trained_run, tmp_path):
    """A run trained with a grasp guide (the guide needs the arm env) restores its learner
    from the sizes alone, as any run: the guide shapes no network."""
    run = tmp_path / "guided"
    shutil.copytree(trained_run, run)
    cfg = json.loads((run / "config.json").read_text())
    cfg["guide"] = {**cfg.get("guide", {}), "policy": "finger_oracle"}
    (run / "config.json").write_text(json.dumps(cfg))
    got, _, learner, _, _ = ft.restore_learner(run)
    assert got.guide.policy == "finger_oracle"
    actor, _ = restore_actor(trained_run / "iil/checkpoints")
    for a, b in zip(jax.tree.leaves(actor), jax.tree.leaves(learner.actor_params), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_mapped_env_maps_every_observation_and_resets_the_mapper():
    inner = make_env("memory", {"length": 4})
    spec = mp.MapperSpec(2, (4,), residual=True, project_rotations=False)
    params = jax.tree.map(lambda x: x + 0.3, mp.init_params(spec, jax.random.key(0)))
    env = MappedEnv(Delayed(inner), spec, params)
    obs, state = env.reset(jax.random.key(1), env.default_params)
    raw = [-inner.reset(jax.random.key(1), inner.default_params)[0]]
    seen = [obs]
    key = jax.random.key(2)
    for _ in range(6):  # crosses an episode end (length 4)
        key, k = jax.random.split(key)
        obs, state, _, term, trunc, info = env.step(k, state, jnp.zeros(1), env.default_params)
        seen.append(obs)
        raw.append(info["raw_obs"])
    # the truth: the mapper run on each episode's raw observations from a zero state
    first = np.asarray(mp.map_sequence(spec, params, jnp.stack(raw[:4])[:, None], project=False))
    second = np.asarray(mp.map_sequence(spec, params, jnp.stack(raw[4:])[:, None], project=False))
    np.testing.assert_allclose(np.stack(seen[:4]), first[:, 0], atol=1e-6)
    np.testing.assert_allclose(np.stack(seen[4:]), second[:, 0], atol=1e-6)
    assert not np.allclose(np.stack(seen), np.stack(raw))  # the mapper did something


def test_finetune_keeps_the_architecture_starts_from_the_checkpoint_and_moves_weights(
    trained_run, tmp_path
):
    inner = make_env("memory", {"length": 4})
    spec = mp.MapperSpec(2, (4,), residual=True, project_rotations=False)
    mparams = jax.tree.map(lambda x: x + 0.1, mp.init_params(spec, jax.random.key(0)))
    env = MappedEnv(Delayed(inner), spec, mparams)
    out = tmp_path / "adapted"
    res = ft.finetune(
        trained_run, out, {"name": "memory", "length": 4}, {"iters": 4}, env=env, progress=False
    )
    _, _, learner0, _, _ = ft.restore_learner(trained_run)
    start = res["initial_learner"]
    # starts from the checkpoint's exact learner: actor, critics, temperature, optimisers
    for a, b in zip(jax.tree.leaves(learner0), jax.tree.leaves(start), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    cfg = res["config"]
    nets = Networks(2, 1, cfg.network)
    obs = jax.random.normal(jax.random.key(3), (20, 2))
    src_actor, _ = restore_actor(trained_run / "iil/checkpoints")
    np.testing.assert_array_equal(
        _det_actions(nets, start.actor_params, obs), _det_actions(nets, src_actor, obs)
    )
    # architecture unchanged, weights moved
    final = res["state"].learner
    tree_a, tree_b = jax.tree.structure(src_actor), jax.tree.structure(final.actor_params)
    assert tree_a == tree_b
    shapes = lambda t: [x.shape for x in jax.tree.leaves(t)]  # noqa: E731
    assert shapes(src_actor) == shapes(final.actor_params)
    moved = [
        float(jnp.abs(a - b).max())
        for a, b in zip(
            jax.tree.leaves(src_actor), jax.tree.leaves(final.actor_params), strict=True
        )
    ]
    assert max(moved) > 1e-4
    assert int(final.updates) == int(learner0.updates) + 2 * cfg.loop.updates_per_iter
    net_src = json.loads((trained_run / "iil/network.json").read_text())
    net_ft = json.loads((out / "finetune/network.json").read_text())
    for key in ("gru_sizes", "mlp_hidden", "critic_gru_sizes", "obs_dim", "act_dim"):
        assert net_src[key] == net_ft[key]
    assert json.loads((out / "source.json").read_text())["step"] == 3
    with pytest.raises(InputError, match="already holds checkpoints"):
        ft.finetune(trained_run, out, {"name": "memory", "length": 4}, {"iters": 4}, env=env)


def test_finetune_refuses_bad_inputs(trained_run, tmp_path):
    with pytest.raises(InputError, match="does not exist"):
        ft.restore_learner(tmp_path / "nope")
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match="config.json"):
        ft.restore_learner(tmp_path / "empty")
    other = tmp_path / "other"
    shutil.copytree(trained_run, other)
    cfg = json.loads((other / "config.json").read_text())
    cfg["network"]["gru_sizes"] = [8]
    (other / "config.json").write_text(json.dumps(cfg))
    with pytest.raises(InputError, match="not this run's networks"):
        ft.restore_learner(other)
    with pytest.raises(InputError, match="loop.capacity"):
        ft.finetune(trained_run, tmp_path / "o", {"name": "memory"}, {"capacity": 3})
    with pytest.raises(InputError, match="observation and action sizes"):
        ft.finetune(trained_run, tmp_path / "o", {"name": "point_mass"}, {"iters": 3})


def test_an_anchored_finetuning_keeps_its_frozen_anchor_resumes_and_exports(trained_run, tmp_path):
    """With an anchor: the anchor is the checkpoint's actor, frozen, and its carry (not the
    actor's) is stored with each window; a resumed fine-tuning continues as an uninterrupted
    one (anchor restored); another anchor cannot resume it; `jaxiil export` still reads it."""
    from jaxiil.agents.export import export_policy, policy_arrays

    section, anchor = {"name": "memory", "length": 4}, {"anchor_weight": 2.0}
    run = lambda out, iters, **kw: ft.finetune(  # noqa: E731
        trained_run, out, section, {"iters": iters}, progress=False, anchor=anchor, **kw
    )
    whole = run(tmp_path / "whole", 6)
    run(tmp_path / "parts", 4)
    parts = run(tmp_path / "parts", 6, resume=True)
    src_actor, _ = restore_actor(trained_run / "iil/checkpoints")
    leaves = lambda t: [np.asarray(x) for x in jax.tree.leaves(t)]  # noqa: E731
    for res in (whole, parts):
        state = res["state"]
        assert int(state.iteration) == 6 and res["config"].finetune.anchor_weight == 2.0
        for a, b in zip(leaves(src_actor), leaves(state.anchor_params), strict=True):
            np.testing.assert_array_equal(a, b)  # frozen: never updated
    # the resume restored everything, the anchor included (the keys as their raw bits)
    bits = lambda s: leaves(s.replace(key=jax.random.key_data(s.key)))  # noqa: E731
    for a, b in zip(bits(whole["state"]), bits(parts["state"]), strict=True):
        np.testing.assert_array_equal(a, b)
    # the windows collected before any update (3 of the 6 iterations: 2 warm-up, then the
    # collection that precedes the first updates) start where the actor's carry is the
    # anchor's; after the updates the two carries part (the anchor runs its own network)
    state = whole["state"]
    start, n = state.buffer.start_state, 3 * whole["config"].loop.num_envs
    for a, b in zip(leaves(start.actor), leaves(start.anchor), strict=True):
        np.testing.assert_array_equal(a[:n], b[:n])
        assert np.abs(a[:n]).max() > 0
    carry = state.collector.carry
    pairs = zip(leaves(carry.actor), leaves(carry.anchor), strict=True)
    assert max(np.abs(a - b).max() for a, b in pairs) > 1e-5
    rows = (tmp_path / "whole/finetune/metrics.csv").read_text().splitlines()
    header = rows[0].split(",")
    assert "actor_anchor_loss" in header
    last = float(rows[-1].split(",")[header.index("actor_anchor_loss")])
    assert np.isfinite(last) and last > 0
    assert json.loads((tmp_path / "whole/config.json").read_text())["finetune"] == {
        "anchor_weight": 2.0, "anchor_phases": "grasp"
    }  # fmt: skip
    with pytest.raises(InputError, match="finetune.anchor_weight 2.0 -> 1.0"):
        ft.finetune(trained_run, tmp_path / "whole", section, {"iters": 6}, resume=True,
                    anchor={"anchor_weight": 1.0})  # fmt: skip
    with pytest.raises(InputError, match="finetune.anchor_wieght"):
        ft.finetune(trained_run, tmp_path / "o", section, {"iters": 2}, anchor={"anchor_wieght": 1})
    path = export_policy(tmp_path / "whole", tmp_path / "policy.npz")
    with np.load(path) as policy:
        net = json.loads((tmp_path / "whole/finetune/network.json").read_text())
        for key, want in policy_arrays(state.learner.actor_params, net).items():
            np.testing.assert_array_equal(policy[key], want)
