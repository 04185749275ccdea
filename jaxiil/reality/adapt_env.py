"""An env seen through a frozen observation mapper: what the policy sees on the adapted robot.

`MappedEnv(inner, spec, params)` has the API of its inner env (docs/env_contract.md) and replaces
every observation by the mapper's output (`jaxiil.reality.mapper`, projected to rotations). The
mapper is recurrent: its hidden state travels in the env state and restarts from zero with every
episode, at `reset` and at the inner env's auto-reset, exactly as the deployed numpy policy
resets it at each trial. Because the mapper sits inside the env, the learner needs no change:
the actor and both critics receive mapped observations, in training and evaluation alike, and
the mapper's parameters are constants of the compiled program (frozen).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Any

import jax
import jax.numpy as jnp
from flax import struct

from jaxiil.errors import InputError
from jaxiil.reality import mapper as mp


@struct.dataclass
class MappedState:
    """The inner env's state and the mapper's carry (one (H_l,) array per layer)."""

    inner: Any
    carry: tuple


@dataclass(frozen=True, eq=False)
class MappedEnv:
    """`inner` with its observations mapped by a frozen mapper (hashed by identity)."""

    inner: Any
    spec: mp.MapperSpec
    params: Any

    @property
    def observation_size(self) -> int:
        return self.inner.observation_size

    @property
    def action_size(self) -> int:
        return self.inner.action_size

    @functools.cached_property
    def default_params(self) -> Any:
        # computed once (the reality model re-settles the arm for body effects each time it
        # is asked); first asked outside any trace by the learner's context
        return self.inner.default_params

    def __getattr__(self, name: str) -> Any:
        # rates, sizes and configs of the inner env (control_hz, config, ...) read through
        if name in ("inner", "spec", "params", "__dict__"):
            raise AttributeError(name)
        return getattr(self.inner, name)

    def arm_state(self, state: MappedState) -> Any:
        """The simulated arm's EnvState (privileged; see `RealityEnv.arm_state`)."""
        inner = getattr(self.inner, "arm_state", None)
        return state.inner if inner is None else inner(state.inner)

    def _map(self, carry: tuple, obs: jax.Array) -> tuple[tuple, jax.Array]:
        return mp.step(self.spec, self.params, carry, obs)

    def reset(self, key: jax.Array, params: Any) -> tuple[jax.Array, MappedState]:
        """The inner reset; the mapper starts from zero on the first observation."""
        obs, state = self.inner.reset(key, params)
        carry, mapped = self._map(mp.zero_carry(self.spec), obs)
        return mapped, MappedState(state, carry)

    def step(self, key: jax.Array, state: MappedState, action: jax.Array, params: Any):
        """The inner step; `obs` and `info["terminal_obs"]` mapped, `info["raw_obs"]` the
        inner env's observation (post-reset where the episode ended)."""
        out = self.inner.step(key, state.inner, action, params)
        return self._mapped_step(state.carry, *out)

    def step_batch(self, keys, states: MappedState, actions, params: Any, kernel: str = "auto"):
        """`step` over a batch of envs (leading axis; params shared): the inner env's own
        `step_batch` where it has one (the reality model's: the rod batch-minor, the native
        kernel: 22 times faster than vmap(step) for 32 envs of the graspable arm, 9.7 against
        216 ms a step on one core), then the mapper per env."""
        inner_batch = getattr(self.inner, "step_batch", None)
        if inner_batch is None:
            return jax.vmap(self.step, in_axes=(0, 0, 0, None))(keys, states, actions, params)
        out = inner_batch(keys, states.inner, actions, params, kernel=kernel)
        return jax.vmap(self._mapped_step)(states.carry, *out)

    def _mapped_step(self, carry, obs, inner, reward, terminated, truncated, info):
        """Map one env's step of the inner env (the mapper's carry restarts at an episode end)."""
        carry, mapped_end = self._map(carry, info["terminal_obs"])
        # an ended episode: the next observation starts a new trial, mapped from zero
        fresh_carry, mapped_fresh = self._map(mp.zero_carry(self.spec), obs)
        end = terminated | truncated
        carry = jax.tree.map(lambda a, b: jnp.where(end, a, b), fresh_carry, carry)
        mapped = jnp.where(end, mapped_fresh, mapped_end)
        info = {**info, "terminal_obs": mapped_end, "raw_obs": obs}
        return mapped, MappedState(inner, carry), reward, terminated, truncated, info


def effect_set(effects: Any, seed: int = 0) -> Any:
    """An EffectSet from the command-line form "NAME=VALUE,..." or the YAML mapping form."""
    from jaxiil.reality.effects import EffectSet, effects_from_dict, parse_effects

    if isinstance(effects, EffectSet):
        return EffectSet(effects.magnitudes, int(seed), effects.options)
    if effects is None or isinstance(effects, str):
        return parse_effects(effects, seed=int(seed))
    if isinstance(effects, dict):
        body = effects if "effects" in effects else {"effects": effects}
        return effects_from_dict(body, seed=int(seed))
    raise InputError(f"env.effects: expected 'NAME=VALUE,...' or a mapping, got {effects!r}")


def reality_env(
    base: dict[str, Any] | None = None,
    effects: Any = "",
    seed: int = 0,
    mapper: str | None = None,
) -> Any:
    """The registered env `reality`: the reality model around a registered arm env, optionally
    seen through a frozen observation mapper.

    Args:
        base: the wrapped env's config section (default `{name: blind_grasp}`).
        effects: "NAME=VALUE,..." or the YAML mapping (`jaxiil.reality.effects`).
        seed: the effects' seed.
        mapper: path of a `mapper.npz` to put in front of the observations.

    Raises:
        InputError: a base env that is not the arm, bad effects, an unreadable mapper.
    """
    from jaxiil.agents.envs import make_env
    from jaxiil.arm.env import BlindGraspEnv
    from jaxiil.reality.model import RealityEnv

    base = dict(base or {"name": "blind_grasp"})
    if not isinstance(base.get("name"), str):
        raise InputError("env.base.name: a string naming the wrapped env is required")
    inner = make_env(base.pop("name"), base)
    if not isinstance(inner, BlindGraspEnv):
        raise InputError("env.base: the reality model wraps the blind-grasp arm env only")
    if isinstance(seed, bool) or not isinstance(seed, int):
        raise InputError(f"env.seed: expected an integer, got {seed!r}")
    env = RealityEnv(inner, effect_set(effects, seed), seed)
    if mapper is None:
        return env
    spec, params, _ = mp.load_mapper(mapper)
    if spec.obs_dim != env.observation_size:
        raise InputError(
            f"env.mapper: {mapper} maps {spec.obs_dim} observations, the env has "
            f"{env.observation_size}"
        )
    return MappedEnv(env, spec, params)
