"""Shared, compiled-once fixtures of the arm tests (JAX compile time dominates these tests).

One small env config serves every test: the same 5 Hz control and 1e-4 s substep as the
default, but 1.2 s of task and a 1.2 s lift test (12 control steps an episode). Everything a
test varies (object size, mass, placement, rest curvature) lives in EnvParams, so the jitted
functions here are compiled once per session.
"""

from __future__ import annotations

from types import SimpleNamespace

import jax
import pytest

from jaxiil.arm import config as arm_config
from jaxiil.arm import env as arm_env

TEST_CONFIG = {
    "task": {"task_time": 1.2, "lift_time": 0.8, "hold_time": 0.4, "settle_time": 1.0},
}


@pytest.fixture(scope="session")
def arm():
    cfg = arm_config.from_dict(TEST_CONFIG)
    env = arm_env.make_env(cfg)
    return SimpleNamespace(
        cfg=cfg,
        env=env,
        params=env.default_params,
        reset=jax.jit(env.reset),
        step=jax.jit(env.step),
        vreset=jax.jit(jax.vmap(env.reset)),
        vstep=jax.jit(jax.vmap(env.step)),
    )
