"""The env registry: config `env: {name: NAME, <options>}` -> an environment object.

An environment follows docs/env_contract.md (gymnax style: stateless, `reset(key, params)`,
`step(key, state, action, params)`, `observation_size`, `action_size`, `default_params`).
A factory is any callable `factory(**options) -> env`; the options are the `env:` keys other
than `name`. The toy tasks and the wrapped envs of the sim-to-real adaptation (`reality`: the
reality model around another registered env, optionally behind a frozen observation mapper)
are registered here; the arm env registers itself with `register_env("soft_arm", factory)`.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable
from typing import Any

from jaxiil.errors import InputError

_REGISTRY: dict[str, Callable[..., Any]] = {}

INFO_KEYS = (
    "terminal_obs",
    "phase",
    "reward_exploration",
    "reward_grasp",
    "success",
    "encounter",
    "coverage",
    "blowup",
    "nan_action",
)


def register_env(name: str, factory: Callable[..., Any]) -> None:
    """Make `env: {name: NAME, ...}` construct `factory(**options)`; re-registering replaces."""
    if not isinstance(name, str) or not name:
        raise ValueError("an env name must be a non-empty string")
    if not callable(factory):
        raise TypeError(f"the factory for env {name!r} is not callable")
    _REGISTRY[name] = factory


def registered_envs() -> list[str]:
    """The names that `make_env` accepts, sorted."""
    return sorted(_REGISTRY)


def make_env(name: str, options: dict[str, Any] | None = None) -> Any:
    """Construct a registered env.

    Raises:
        InputError: unknown name (the registered ones are listed) or an option the factory
            does not take.
    """
    options = dict(options or {})
    if name not in _REGISTRY:
        raise InputError(
            f"env.name: unknown env {name!r}; registered: {', '.join(registered_envs())}"
        )
    factory = _REGISTRY[name]
    try:
        signature = inspect.signature(factory)
    except (TypeError, ValueError):
        signature = None
    if signature is not None and not any(
        p.kind is inspect.Parameter.VAR_KEYWORD for p in signature.parameters.values()
    ):
        allowed = [p for p in signature.parameters]
        for key in options:
            if key not in allowed:
                raise InputError(
                    f"unknown key env.{key} for env {name!r}; allowed: name, {', '.join(allowed)}"
                )
    try:
        return factory(**options)
    except (TypeError, ValueError) as err:
        raise InputError(f"env {name!r}: bad options {options}: {err}") from None


def _memory(**kwargs: Any) -> Any:
    from jaxiil.agents.toy_tasks import MemoryTask

    return MemoryTask(**kwargs)


def _point_mass(**kwargs: Any) -> Any:
    from jaxiil.agents.toy_tasks import PointMass

    return PointMass(**kwargs)


# signatures of the lazy factories, so that option names are checked without importing jax
_memory.__signature__ = inspect.Signature(  # type: ignore[attr-defined]
    [
        inspect.Parameter(n, inspect.Parameter.KEYWORD_ONLY)
        for n in ("length", "hidden_cue", "privileged")
    ]
)
_point_mass.__signature__ = inspect.Signature(  # type: ignore[attr-defined]
    [
        inspect.Parameter(n, inspect.Parameter.KEYWORD_ONLY)
        for n in ("max_steps", "goal_radius", "success_radius")
    ]
)


def _reality(**kwargs: Any) -> Any:
    from jaxiil.reality.adapt_env import reality_env

    return reality_env(**kwargs)


# the reality model (jaxiil.reality) wrapped around a registered env, optionally seen through
# a frozen observation mapper: `env: {name: reality, base: {name: blind_grasp, ...},
# effects: "imu_misalignment=4,...", seed: 0, mapper: path/mapper.npz}`
_reality.__signature__ = inspect.Signature(  # type: ignore[attr-defined]
    [
        inspect.Parameter(n, inspect.Parameter.KEYWORD_ONLY)
        for n in ("base", "effects", "seed", "mapper")
    ]
)

register_env("memory", _memory)
register_env("point_mass", _point_mass)
register_env("reality", _reality)

# the soft arm registers itself ("blind_grasp", "soft_arm"); its module imports no JAX
import jaxiil.arm.register  # noqa: E402, F401
