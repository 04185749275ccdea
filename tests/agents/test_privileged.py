"""Asymmetric critics (`network.critic_privileged`): the critics' Q heads also take the env's
privileged state, the actor never does."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxiil.agents import replay
from jaxiil.agents.envs import make_env
from jaxiil.agents.losses import make_batch
from jaxiil.agents.train import compiled, init_state
from jaxiil.errors import InputError

from .conftest import make_cfg

HIDDEN = {"name": "memory", "length": 4, "hidden_cue": True, "privileged": True}


def test_an_env_without_privileged_state_is_named():
    cfg = make_cfg(network={"critic_privileged": True})  # the plain memory task has none
    env = make_env(cfg.env.name, cfg.env.kwargs)
    with pytest.raises(InputError, match="critic_privileged.*no privileged state"):
        compiled(cfg, env, "exploration")


def _last_step_values(critic_privileged: bool, iters: int = 30):
    """Train SAC on the hidden-cue memory task; on replayed last steps, the online critics'
    Q(+1) - Q(-1) and the cue (recovered from the reward, cue * a)."""
    cfg = make_cfg(env=HIDDEN, network={"critic_privileged": critic_privileged})
    env = make_env(cfg.env.name, cfg.env.kwargs)
    ctx, fns = compiled(cfg, env, "exploration")
    state = init_state(ctx, jax.random.key(0))
    for i in range(iters):
        warm = i < cfg.loop.warmup_iters
        state, _ = fns["iterate"](state, jnp.asarray(warm), jnp.asarray(not warm))
    seq, start = replay.sample(state.buffer, jax.random.key(1), 256)
    batch = make_batch(ctx.nets, cfg, "exploration", seq, start)
    prepare = ctx.losses[0]
    learner = state.learner
    pre = prepare(
        learner.actor_params, learner.critic_params, learner.target_critic_params,
        state.reference_params, batch,
    )  # fmt: skip

    def q(a):
        action = jnp.full(batch.actions.shape, a)
        critics = learner.critic_params
        return ctx.nets.critic_q(critics, pre.critic_feature, action, batch.privileged)

    gap = np.asarray(jnp.min(q(1.0), -1) - jnp.min(q(-1.0), -1))
    last = np.asarray((batch.phase == 1) & (batch.valid > 0))
    cue = np.sign(np.asarray(batch.rewards) * np.asarray(batch.actions[..., 0]))
    keep = last & (cue != 0)
    stored = None if batch.privileged is None else np.asarray(batch.privileged[..., 0])[keep]
    return gap[keep], cue[keep], stored


@pytest.mark.slow
def test_only_a_critic_given_the_privileged_cue_values_the_last_action():
    """The cue is never observed and decides the last step's reward (cue * a). A critic that
    takes it as privileged state learns Q(+1) - Q(-1) with the cue's sign; one that does not
    cannot tell the cases apart (the sign agrees with the cue about half the time)."""
    gap, cue, stored = _last_step_values(True)
    assert len(cue) > 50
    # the replay stored the cue of the step's own state (the reward's sign says which it was)
    np.testing.assert_array_equal(stored, cue)
    agree = np.mean(np.sign(gap) == cue)
    assert agree >= 0.9, agree
    gap0, cue0, stored0 = _last_step_values(False)
    assert stored0 is None  # nothing privileged is stored for a plain critic
    agree0 = np.mean(np.sign(gap0) == cue0)
    assert 0.2 <= agree0 <= 0.8, agree0
