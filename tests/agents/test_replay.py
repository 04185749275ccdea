from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxiil.agents import replay
from jaxiil.agents.envs import make_env
from jaxiil.agents.networks import unroll
from jaxiil.agents.train import compiled, init_state


def _seq(values):
    """Sequences whose obs carry an id, leaves (N, 3, ...)."""
    n = len(values)
    t = replay.empty_transitions((n, 3), obs_dim=1, act_dim=1)
    return t.replace(
        obs=jnp.broadcast_to(jnp.asarray(values, jnp.float32)[:, None, None], (n, 3, 1))
    )


def test_ring_buffer_wraps_and_samples_only_filled_slots():
    example = replay.empty_transitions((3,), 1, 1)
    buf = replay.init(example, {"h": jnp.zeros(2)}, capacity=5)
    buf = replay.add(buf, _seq([1, 2, 3]), {"h": jnp.ones((3, 2))})
    assert int(buf.size) == 3 and int(buf.insert_pos) == 3
    seqs, _ = replay.sample(buf, jax.random.key(0), 400)
    assert set(np.unique(seqs.obs[:, 0, 0])) == {1.0, 2.0, 3.0}
    buf = replay.add(buf, _seq([4, 5, 6, 7]), {"h": 2 * jnp.ones((4, 2))})
    assert int(buf.size) == 5 and int(buf.insert_pos) == 2
    np.testing.assert_array_equal(buf.data.obs[:, 0, 0], [6, 7, 3, 4, 5])  # 1, 2 overwritten
    np.testing.assert_array_equal(buf.start_state["h"][:, 0], [2, 2, 1, 2, 2])
    with pytest.raises(ValueError, match="capacity"):
        replay.add(buf, _seq(list(range(6))), {"h": jnp.ones((6, 2))})


def test_stored_state_and_burn_in_overlap_reproduce_collection(tiny_cfg):
    """Unrolling from a sequence's stored state over its steps gives the collector's carry, and
    consecutive sequences of an env overlap by exactly the burn-in."""
    cfg = tiny_cfg()  # the memory task with prev_action inputs: episodes of 4 in windows of 12
    assert cfg.network.prev_action
    env = make_env(cfg.env.name, cfg.env.kwargs)
    ctx, fns = compiled(cfg, env, "exploration")
    state = init_state(ctx, jax.random.key(0))
    for _ in range(3):
        state, _ = fns["warmup_step"](state)
    before = state
    state, _ = fns["train_step"](state)
    nets, n, burn = ctx.nets, cfg.loop.num_envs, cfg.replay.burn_in
    data, start = state.buffer.data, state.buffer.start_state
    last = slice(3 * n, 4 * n)  # the newest sequence of each env
    # overlap: the newest sequence starts with the previous one's last burn_in steps
    np.testing.assert_array_equal(data.obs[last][:, :burn], data.obs[2 * n : 3 * n][:, -burn:])
    np.testing.assert_array_equal(
        data.action[last][:, :burn], data.action[2 * n : 3 * n][:, -burn:]
    )
    seq = jax.tree.map(lambda x: jnp.swapaxes(x[last], 0, 1), data)
    st = jax.tree.map(lambda x: x[last], start)
    prev = jnp.concatenate([st.prev_action[None], seq.action[:-1]])
    prev = jnp.where(seq.reset[..., None], 0.0, prev)
    xs = nets.policy_input(seq.obs, prev)
    p = before.learner  # the collection ran with the params from before the updates
    actor, _, _ = unroll(
        lambda c, x: nets.actor_step(p.actor_params, c, x), st.actor, xs, seq.reset
    )
    for a, b in zip(actor, state.collector.carry.actor, strict=True):
        np.testing.assert_allclose(a, b, atol=1e-5)
    assert seq.reset.any() and not seq.reset.all()  # the windows do cross episode boundaries
    np.testing.assert_array_equal(state.collector.carry.prev_action, seq.action[-1])
    # next_obs equals the following obs except at episode ends
    same = ~seq.reset[1:]
    np.testing.assert_allclose(np.asarray(seq.next_obs[:-1])[same], np.asarray(seq.obs[1:])[same])


def test_whole_episode_windows_start_at_episode_starts(tiny_cfg):
    """With steps_per_iter equal to the (fixed) episode length and no burn-in, every stored
    sequence is one whole episode: its first step starts the episode and no other step does,
    so a window's stored start state is never used and `start_state: zero` is exact
    (the premise of experiments/configs/cpu_careful_iil_ep.yaml)."""
    from jaxiil.agents.losses import make_batch, unroll_window

    cfg = tiny_cfg(replay={"burn_in": 0}, loop={"steps_per_iter": 4})  # memory episodes of 4
    env = make_env(cfg.env.name, cfg.env.kwargs)
    ctx, fns = compiled(cfg, env, "exploration")
    state = init_state(ctx, jax.random.key(1))
    for _ in range(2):
        state, _ = fns["warmup_step"](state)
    state, _ = fns["train_step"](state)
    size = int(state.buffer.size)
    assert size == 3 * cfg.loop.num_envs
    seqs = jax.tree.map(lambda x: x[:size], state.buffer.data)
    starts = jax.tree.map(lambda x: x[:size], state.buffer.start_state)
    assert bool(seqs.reset[:, 0].all()) and not bool(seqs.reset[:, 1:].any())
    # stored collector states are not zero after the first iteration, yet the window's outputs
    # do not depend on them
    assert any(float(jnp.abs(h).max()) > 0 for h in starts.actor)
    nets, params = ctx.nets, state.learner.actor_params
    outs = []
    for mode in ("stored", "zero"):
        c = dataclasses.replace(cfg, replay=dataclasses.replace(cfg.replay, start_state=mode))
        batch = make_batch(nets, c, "exploration", seqs, starts)
        _, ys = unroll_window(nets.actor_step, params, batch.start.actor, batch, 0)
        outs.append(ys)
    for a, b in zip(jax.tree.leaves(outs[0]), jax.tree.leaves(outs[1]), strict=True):
        np.testing.assert_array_equal(a, b)
