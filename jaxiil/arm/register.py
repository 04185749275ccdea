"""Registers the blind-grasp env with the learner's registry (`jaxiil.agents.envs`).

Importing this module makes `env: {name: blind_grasp, ...}` (and its alias `soft_arm`, the
name `jaxiil.agents.envs` mentions) construct a `BlindGraspEnv`. Options:

    env:
      name: blind_grasp
      config: experiments/configs/arm_default.yaml   # optional; the defaults otherwise
      task: {task_time: 20.0}                         # optional section overrides, any section

The factory imports JAX only when called.
"""

from __future__ import annotations

from typing import Any

from jaxiil.agents.envs import register_env

NAMES = ("blind_grasp", "soft_arm")


def blind_grasp(config: str | None = None, **sections: Any):
    """A BlindGraspEnv from an optional YAML file and per-section overrides.

    Args:
      config: path of an arm config YAML (see experiments/configs/arm_default.yaml).
      **sections: section name -> mapping of keys to override (e.g. task={"task_time": 20}).

    Raises:
      InputError: an unreadable file, an unknown section or key, or a bad value.
    """
    from jaxiil.arm.env import make_env

    return make_env(arm_env_config(config, **sections))


def arm_env_config(config: str | None = None, **sections: Any):
    """The validated ArmEnvConfig `blind_grasp` builds its env from, without building it."""
    from jaxiil.arm import config as arm_config

    base = arm_config.to_dict(arm_config.load(config)) if config else {}
    return arm_config.from_dict(arm_config.merge(base, sections))


for _name in NAMES:
    register_env(_name, blind_grasp)
