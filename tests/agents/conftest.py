"""Shared tiny configurations: small networks so that the suite compiles quickly on 2 cores.

Tests that can share `TINY` unchanged (up to seed, iteration counts and cadences, which are not
traced) share its compiled functions, within a worker and through the persistent cache.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import jax
import pytest

from jaxiil.agents.config import TrainConfig, config_from_dict

# compile time dominates this suite on 2 cores: share compiled programs between the pytest
# workers (and between runs on one machine) through JAX's persistent cache
jax.config.update(
    "jax_compilation_cache_dir",
    str(Path(tempfile.gettempdir()) / f"jaxiil-agents-jax-cache-{os.getuid()}"),
)
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)

TINY = {
    "env": {"name": "memory", "length": 4},
    "network": {
        "gru_sizes": [16],
        "mlp_hidden": [16],
        "critic_gru_sizes": [16],
        "critic_mlp_hidden": [16],
        "prev_action": True,
    },
    "replay": {"capacity": 256, "burn_in": 4},
    "sac": {
        "batch_size": 16,
        "gamma": 0.9,
        "tau": 0.01,
        "actor_lr": 1e-3,
        "critic_lr": 1e-3,
        "alpha_lr": 1e-3,
        "init_alpha": 0.1,
    },
    "iil": {"schedule": "linear", "start": 1.0, "floor": 0.0, "decay_updates": 16},
    "loop": {
        "num_envs": 16,
        "steps_per_iter": 8,
        "updates_per_iter": 4,
        "warmup_iters": 2,
        "exploration_iters": 6,
        "iil_iters": 6,
        "eval_every": 0,
        "eval_envs": 16,
        "eval_steps": 8,
        "checkpoint_every": 3,
        "keep_checkpoints": 2,
        "progress": False,
    },
}


def _merge(base: dict, over: dict) -> dict:
    out = dict(base)
    for k, v in over.items():
        out[k] = (
            _merge(out[k], v)
            if isinstance(v, dict) and isinstance(out.get(k), dict) and k != "env"
            else v
        )
    return out


def make_cfg(**over) -> TrainConfig:
    """The tiny memory-task config with sections overridden (merged key by key)."""
    return config_from_dict(_merge(TINY, over))


@pytest.fixture
def tiny_cfg():
    return make_cfg
