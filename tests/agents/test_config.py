from __future__ import annotations

from pathlib import Path

import pytest

from jaxiil.agents.config import TrainConfig, config_from_dict, config_to_dict, load_config, replace
from jaxiil.agents.envs import make_env, register_env, registered_envs
from jaxiil.errors import InputError

REPO = Path(__file__).resolve().parents[2]


def test_defaults_follow_the_paper():
    cfg = TrainConfig()
    assert cfg.network.gru_sizes == (256, 256)
    assert cfg.network.mlp_hidden == (256,)
    assert cfg.seq_len == cfg.replay.burn_in + cfg.loop.steps_per_iter


@pytest.mark.parametrize(
    "data, named",
    [
        ({"sac": {"gama": 0.9}}, "sac.gama"),
        ({"netwrk": {}}, "netwrk"),
        ({"loop": {"num_envs": 4, "warmup": 1}}, "loop.warmup"),
        ({"iil": {"schedule": "exponential"}}, "iil.schedule"),
        ({"sac": {"batch_size": 3.5}}, "sac.batch_size"),
        ({"sac": {"batch_size": True}}, "sac.batch_size"),
        ({"network": {"gru_sizes": 32}}, "network.gru_sizes"),
        ({"network": {"gru_sizes": [32, "x"]}}, "network.gru_sizes[1]"),
        ({"network": {"prev_action": "yes"}}, "network.prev_action"),
        ({"sac": {"gamma": 1.5}}, "sac.gamma"),
        ({"env": {"length": 3}}, "env.name"),
        ({"loop": {"steps_per_iter": 2}, "replay": {"burn_in": 4}}, "loop.steps_per_iter"),
        ({"loop": {"env_kernel": "gpu"}}, "loop.env_kernel"),
        ({"iil": {"decay_env_steps": 0}}, "iil.decay_env_steps"),
        ({"iil": {"decay_updates": 10, "decay_env_steps": 10}}, "iil.decay_env_steps"),
    ],
)
def test_bad_key_or_value_is_named(data, named):
    with pytest.raises(InputError) as err:
        config_from_dict(data)
    assert named in str(err.value)


def test_unknown_env_and_env_option_are_named():
    with pytest.raises(InputError, match="unknown env 'nope'"):
        make_env("nope", {})
    with pytest.raises(InputError, match="env.lenght"):
        make_env("memory", {"lenght": 3})
    assert {"memory", "point_mass"} <= set(registered_envs())


def test_register_env_makes_a_name_constructible():
    sentinel = object()
    register_env("test_sentinel_env", lambda scale=1: (sentinel, scale))
    assert make_env("test_sentinel_env", {"scale": 2}) == (sentinel, 2)


def test_round_trip_and_replace():
    cfg = config_from_dict(
        {"env": {"name": "point_mass", "max_steps": 10}, "network": {"gru_sizes": [8]}}
    )
    assert config_from_dict(config_to_dict(cfg)) == cfg
    cfg2 = replace(cfg, seed=3, loop={"num_envs": 2})
    assert (cfg2.seed, cfg2.loop.num_envs, cfg2.network.gru_sizes) == (3, 2, (8,))
    assert cfg2.env.kwargs == {"max_steps": 10}


def test_toy_memory_yaml_loads_and_every_key_is_commented():
    path = REPO / "experiments/configs/toy_memory.yaml"
    cfg = load_config(path)
    assert cfg.env.name == "memory"
    for line in path.read_text().splitlines():
        if line.strip() and not line.strip().startswith("#"):
            assert "#" in line or line.rstrip().endswith(":"), f"uncommented key: {line!r}"


def test_yaml_error_names_the_file(tmp_path):
    p = tmp_path / "bad.yaml"
    p.write_text("sac:\n  gammma: 0.9\n")
    with pytest.raises(InputError, match=r"bad.yaml.*sac.gammma"):
        load_config(p)
    with pytest.raises(InputError, match="does not exist"):
        load_config(tmp_path / "missing.yaml")


def test_env_kernel_key_reaches_the_arm_step_batch():
    """loop.env_kernel picks the kernel step_envs passes to a step_batch that takes one, and
    nothing for an env whose step_batch does not (or that has none)."""
    from jaxiil.agents import train
    from jaxiil.arm.register import blind_grasp

    assert config_from_dict({}).loop.env_kernel == "auto"
    arm = blind_grasp(arm={"n_elem": 4})
    for kernel in ("xla", "native", "auto"):
        stepper = train.step_envs(
            arm, config_from_dict({"loop": {"env_kernel": kernel}}).loop.env_kernel
        )
        assert stepper.func == arm.step_batch and stepper.keywords == {"kernel": kernel}
    toy = make_env("point_mass", {})
    assert train.env_kernel(toy, "native") is None
