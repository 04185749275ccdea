"""Measuring a policy in an env: success, encounter rate, coverage and return over one episode.

Each condition of `jaxiil gap adapt` (the simulation-trained policy as is, with the mapper, with
mapper and fine-tuning, a policy trained with the effects in its simulator) is one actor in one
env, run deterministically (`tanh(mean)`, as deployed) in `n_envs` envs for exactly one episode
from the same reset keys, so every condition meets the same object placements. The episode
metrics are those of the trainer's evaluation (`jaxiil.agents.train.evaluate`); `return` is the
sum of the stage's reward (the grasp reward for an IIL-trained policy).
"""

from __future__ import annotations

import math
import time
from functools import partial
from typing import Any

import jax

from jaxiil.agents.config import TrainConfig, replace
from jaxiil.agents.train import evaluate, make_context
from jaxiil.errors import InputError

# the paper's success rates over the tested workspace ("Results"), for reference
PAPER = {"simulation": 0.914, "real_arm": 0.711}
_COMPILED: dict = {}  # (env id, network, stage, envs, steps) -> (env kept alive, jitted evaluate)


def episode_steps(env: Any) -> int:
    """Control steps of one episode of the arm env (task and lift test)."""
    try:
        return int(env.config.task.episode_steps)
    except AttributeError:
        raise InputError("measure: the env has no arm task config (episode length)") from None


def wilson(k: float, n: float, z: float = 1.96) -> tuple[float, float]:
    """The 95 % Wilson score interval of a rate k / n (NaN, NaN without episodes)."""
    if n <= 0:
        return math.nan, math.nan
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return max(0.0, centre - half), min(1.0, centre + half)


def measure(
    cfg: TrainConfig,
    stage: str,
    env: Any,
    actor_params: Any,
    key: jax.Array,
    n_envs: int,
) -> dict[str, float]:
    """One deterministic episode of the actor in each of `n_envs` envs.

    Args:
        cfg: the policy's training config (its networks; the env section is not used).
        stage: the objective whose reward `return` sums ("iil": grasp, "exploration").
        env: the env to measure in (nominal, reality model, or mapped reality model).
        key: the evaluation key: the same key gives every condition the same placements.

    Returns:
        success, encounter, coverage, return, episodes, success_lo / success_hi (95 % Wilson),
        blowups, wall_s.
    """
    steps = episode_steps(env)
    # evaluation reads only the networks, the env and the loop sizes: policies of the same
    # architecture in the same env object share one compiled function (the actor is an argument)
    sig = (id(env), cfg.network, stage, n_envs, steps)
    if sig not in _COMPILED:
        # evaluation never runs a grasp guide (nor builds one for an env it was not made for)
        cfg = replace(
            cfg, loop={"eval_envs": n_envs, "eval_steps": steps}, guide={"policy": "none"}
        )
        _COMPILED[sig] = (env, jax.jit(partial(evaluate, make_context(cfg, env, stage))))
    t = time.perf_counter()
    out = jax.device_get(_COMPILED[sig][1](actor_params, key))
    res = {k: float(v) for k, v in out.items()}
    n = res["episodes"]
    res["success_lo"], res["success_hi"] = wilson(res["success"] * n, n)
    res["wall_s"] = time.perf_counter() - t
    return res
