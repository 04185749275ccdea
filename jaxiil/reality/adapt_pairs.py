"""Synchronized real and simulated trajectories under the same actions: the mapper's data.

A trial starts both envs from the same reset key (the same object placement and initial state
of the arm), drives the "real" one (the reality model, or a stand-in) closed loop and records
its observations and actions, then replays the same actions open loop in the nominal simulator.
Observation k is the one after action k-1 (observation 0 is the reset's), step for step in both:

    real:  o_0^r  a_0  o_1^r  a_1  ...  o_K^r        (actions chosen on the real observations)
    sim:   o_0^s  a_0  o_1^s  a_1  ...  o_K^s        (the same actions, nominal physics)

The actions come from one of two drivers, half the trials each by default:
- "policy": the trained actor, sampling from its Gaussian (so the data cover what the policy
  does, with some spread), on the raw real observations;
- "random": smooth random commands, a_k = clip(rho a_{k-1} + sqrt(1 - rho^2) eps_k, -1, 1),
  which reach states the policy never visits.
A trial in which either env ended early (a blow-up) is dropped and counted.
"""

from __future__ import annotations

from functools import partial
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jaxiil.agents import distributions
from jaxiil.agents.networks import Networks

SMOOTH_RHO = 0.8  # correlation of the random commands from one control step to the next


def _real_rollout(real_env, params, nets: Networks, actor_params, n_steps: int, use_policy, key):
    """One closed-loop trial of `real_env` (single env; vmapped by the caller).

    Returns:
        obs (n_steps + 1, D), actions (n_steps, A), ended_early () bool.
    """
    k_reset, k_run = jax.random.split(key)
    obs0, state0 = real_env.reset(k_reset, params)
    carry0 = nets.zero_state().actor
    a0 = jnp.zeros((nets.act_dim,))

    def body(c, k):
        state, obs, h, a_prev, prev_noise, ended = c
        k_act, k_noise, k_env = jax.random.split(k, 3)
        x = nets.policy_input(obs, a_prev)
        h, (mean, log_std) = nets.actor_step(actor_params, h, x)
        a_pol, _ = distributions.sample(k_act, mean, log_std)
        noise = SMOOTH_RHO * prev_noise + jnp.sqrt(1 - SMOOTH_RHO**2) * jax.random.normal(
            k_noise, prev_noise.shape
        )
        action = jnp.where(use_policy, a_pol, jnp.clip(noise, -1.0, 1.0))
        obs_next, state, _, term, trunc, info = real_env.step(k_env, state, action, params)
        out = info["terminal_obs"]
        return (state, obs_next, h, action, noise, ended | term | trunc), (out, action, ended)

    init = (state0, obs0, carry0, a0, jnp.zeros((nets.act_dim,)), jnp.zeros((), bool))
    (_, _, _, _, _, _), (obs, actions, ended_before) = jax.lax.scan(
        body, init, jax.random.split(k_run, n_steps)
    )
    # ended before the last step (the last step may end the episode normally)
    return jnp.concatenate([obs0[None], obs]), actions, jnp.any(ended_before)


def _sim_replay(sim_env, params, actions, key):
    """The same actions open loop in the nominal env from the same reset key."""
    k_reset, k_run = jax.random.split(key)
    obs0, state0 = sim_env.reset(k_reset, params)

    def body(c, inp):
        state, ended = c
        a, k = inp
        _, state, _, term, trunc, info = sim_env.step(k, state, a, params)
        return (state, ended | term | trunc), (info["terminal_obs"], ended)

    keys = jax.random.split(k_run, actions.shape[0])
    _, (obs, ended_before) = jax.lax.scan(body, (state0, jnp.zeros((), bool)), (actions, keys))
    return jnp.concatenate([obs0[None], obs]), jnp.any(ended_before)


def _pairs(real_env, sim_env, nets, n_steps, env_params, actor_params, keys, use_policy):
    real_params, sim_params = env_params

    def one(k, pol):
        real, actions, real_end = _real_rollout(
            real_env, real_params, nets, actor_params, n_steps, pol, k
        )
        sim, sim_end = _sim_replay(sim_env, sim_params, actions, k)
        return real, sim, actions, real_end | sim_end

    return jax.vmap(one)(keys, use_policy)


def collect_pairs(
    real_env: Any,
    sim_env: Any,
    nets: Networks,
    actor_params: Any,
    n_trials: int,
    n_steps: int,
    key: jax.Array,
    policy_fraction: float = 0.5,
    batch: int = 32,
) -> dict[str, Any]:
    """Paired trials (see the module docstring).

    Args:
        real_env, sim_env: envs of the same observation and action sizes whose `reset` with the
            same key starts the same trial (the reality model and its nominal base env).
        nets, actor_params: the trained actor (the "policy" driver).
        n_trials: trials to run (some may be dropped); n_steps: control steps per trial (at most
            the episode length).
        policy_fraction: share of trials driven by the policy, the rest by random commands.
        batch: trials simulated at once.

    Returns:
        {"real": (N, n_steps + 1, D), "sim": (N, n_steps + 1, D), "actions": (N, n_steps, A),
         "policy": (N,) bool driver, "dropped": int} as numpy arrays.
    """
    keys = jax.random.split(key, n_trials)
    n_policy = int(round(policy_fraction * n_trials))
    use_policy = jnp.arange(n_trials) < n_policy
    # a closure, not static arguments: an env need not be hashable. The env params are built
    # here, outside the trace: an env that caches them would otherwise keep tracers
    env_params = (real_env.default_params, sim_env.default_params)
    pairs = jax.jit(partial(_pairs, real_env, sim_env, nets, n_steps))
    parts: list[tuple] = []
    for start in range(0, n_trials, batch):
        ks, pol = keys[start : start + batch], use_policy[start : start + batch]
        if ks.shape[0] < batch:  # pad the last batch: one compiled shape
            pad = batch - ks.shape[0]
            ks = jnp.concatenate([ks, keys[:pad]])
            pol = jnp.concatenate([pol, use_policy[:pad]])
            out = pairs(env_params, actor_params, ks, pol)
            out = jax.tree.map(lambda x, p=pad: x[: batch - p], out)
        else:
            out = pairs(env_params, actor_params, ks, pol)
        parts.append(jax.device_get(out))
    real, sim, actions, ended = (np.concatenate(x) for x in zip(*parts, strict=True))
    pol = np.asarray(use_policy)
    finite = np.all(np.isfinite(real), axis=(1, 2)) & np.all(np.isfinite(sim), axis=(1, 2))
    keep = ~ended & finite
    return {
        "real": real[keep],
        "sim": sim[keep],
        "actions": actions[keep],
        "policy": pol[keep],
        "dropped": int((~keep).sum()),
    }
