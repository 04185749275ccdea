"""The blind-grasp env is reachable through the learner's registry, with checked options."""

from __future__ import annotations

import pytest

from jaxiil.agents import envs
from jaxiil.errors import InputError


def test_blind_grasp_is_registered_and_takes_section_overrides():
    import jaxiil.arm.register  # noqa: F401

    assert "blind_grasp" in envs.registered_envs()
    env = envs.make_env("blind_grasp", {"task": {"task_time": 3.0}, "coverage": {"cells": 6}})
    assert env.config.task.task_time == 3.0 and env.config.coverage.cells == 6
    assert env.observation_size == 36 and env.action_size == 4
    with pytest.raises(InputError, match="task.task_tme"):
        envs.make_env("blind_grasp", {"task": {"task_tme": 3.0}})
    with pytest.raises(InputError, match="cannot read"):
        envs.make_env("blind_grasp", {"config": "/nonexistent/arm.yaml"})
