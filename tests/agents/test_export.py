"""Export: the numpy deploy policy reproduces the flax actor (docs/policy_format.md)."""

from __future__ import annotations

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxiil.agents import distributions, program
from jaxiil.agents.checkpoint import restore_actor
from jaxiil.agents.config import NetworkConfig
from jaxiil.agents.export import export_policy, policy_arrays, policy_header
from jaxiil.agents.export import mapper_entry as export_mapper_entry
from jaxiil.agents.networks import Networks
from jaxiil.deploy.policy import NumpyPolicy
from jaxiil.deploy.policy_format import read_policy_npz, write_policy_npz
from jaxiil.errors import InputError

from .conftest import make_cfg


def _flax_actions(nets, params, obs):
    """Deterministic actions of the flax actor along one episode from zero state."""
    t = obs.shape[0]
    prev = jnp.zeros((1, nets.act_dim))

    def step(carry, o):
        h, prev = carry
        h, (mean, _) = nets.actor_step(params, h, nets.policy_input(o[None], prev))
        a = distributions.mode(mean)
        return (h, a), a[0]

    _, actions = jax.lax.scan(step, (nets.zero_state((1,)).actor, prev), obs)
    assert actions.shape == (t, nets.act_dim)
    return np.asarray(actions)


@pytest.mark.parametrize("prev_action, activation", [(False, "relu"), (True, "tanh")])
def test_numpy_policy_matches_flax_over_1000_steps(tmp_path, prev_action, activation):
    cfg = NetworkConfig(
        gru_sizes=(16, 8), mlp_hidden=(16,), activation=activation, prev_action=prev_action
    )
    nets = Networks(obs_dim=5, act_dim=3, cfg=cfg)
    params = nets.init_actor(jax.random.key(0))
    network = {
        "obs_dim": 5,
        "act_dim": 3,
        "gru_sizes": [16, 8],
        "mlp_hidden": [16],
        "activation": activation,
        "prev_action": prev_action,
    }
    path = write_policy_npz(
        tmp_path / "p.npz", policy_header(network, {"run": "test"}), policy_arrays(params, network)
    )
    obs = np.asarray(jax.random.normal(jax.random.key(1), (1000, 5)), np.float32)
    policy = NumpyPolicy.from_file(path)
    policy.reset()
    np_actions = policy.run(obs)
    flax_actions = _flax_actions(nets, params, jnp.asarray(obs))
    assert np.abs(flax_actions).max() > 0.1  # non-trivial actions
    np.testing.assert_allclose(np_actions, flax_actions, atol=1e-5)


def test_export_of_a_trained_run(tmp_path):
    """The newest actor, and with `average_last` the mean of the newest checkpoints' weights
    (checkpoints at 3 and 6, `make_cfg`'s checkpoint_every 3 and keep 2)."""
    cfg = make_cfg(loop={"exploration_iters": 6})
    program.train(cfg, tmp_path / "run", ("exploration",))
    out = export_policy(tmp_path / "run", tmp_path / "policy.npz")
    header, _ = read_policy_npz(out)
    assert header["source"]["stage"] == "exploration" and header["source"]["step"] == 6
    assert "steps" not in header["source"]
    assert header["gru_sizes"] == [16] and header["obs_dim"] == 2 and header["act_dim"] == 1
    network = json.loads((tmp_path / "run/exploration/network.json").read_text())
    ckpts = tmp_path / "run/exploration/checkpoints"
    params, _ = restore_actor(ckpts)
    nets = Networks(network["obs_dim"], network["act_dim"], cfg.network)
    obs = np.asarray(jax.random.normal(jax.random.key(2), (50, 2)), np.float32)
    policy = NumpyPolicy.from_file(out)
    policy.reset()
    np.testing.assert_allclose(
        policy.run(obs), _flax_actions(nets, params, jnp.asarray(obs)), atol=1e-5
    )
    out = export_policy(tmp_path / "run", tmp_path / "mean.npz", average_last=2)
    header, _ = read_policy_npz(out)
    assert header["source"]["steps"] == [3, 6] and header["source"]["step"] == 6
    mean = jax.tree.map(
        lambda a, b: (a + b) / 2, restore_actor(ckpts, 3)[0], restore_actor(ckpts, 6)[0]
    )
    policy = NumpyPolicy.from_file(out)
    policy.reset()
    mean_actions = _flax_actions(nets, mean, jnp.asarray(obs))
    np.testing.assert_allclose(policy.run(obs), mean_actions, atol=1e-5)
    # the mean is its own actor: it acts unlike the newest checkpoint
    assert np.abs(mean_actions - _flax_actions(nets, params, jnp.asarray(obs))).max() > 1e-3
    with pytest.raises(InputError, match="only 2 kept"):
        export_policy(tmp_path / "run", tmp_path / "p.npz", average_last=3)


def test_export_refuses_a_policy_trained_with_the_phase_oracle(tmp_path):
    """The oracle's input (the privileged phase) has no sensor on the robot: whether it is set
    in the run's env options or in the arm file it recorded (read from the run's copy)."""
    cfg = make_cfg(loop={"exploration_iters": 3})
    program.train(cfg, tmp_path / "run", ("exploration",))
    run = tmp_path / "run"
    config = json.loads((run / "config.json").read_text())
    config["env"] = {"name": "blind_grasp", "sensors": {"phase_oracle": True}}
    (run / "config.json").write_text(json.dumps(config))
    with pytest.raises(InputError, match="phase_oracle"):
        export_policy(run, tmp_path / "p.npz")
    (run / "env_files").mkdir(exist_ok=True)
    (run / "env_files" / "0_arm_oracle.yaml").write_text("sensors:\n  phase_oracle: true\n")
    (run / "env_files.json").write_text(
        json.dumps({"gone/arm_oracle.yaml": {"copy": "env_files/0_arm_oracle.yaml"}})
    )
    config["env"] = {"name": "blind_grasp", "config": "gone/arm_oracle.yaml"}
    (run / "config.json").write_text(json.dumps(config))
    with pytest.raises(InputError, match="phase_oracle"):
        export_policy(run, tmp_path / "p.npz")
    config["env"] = {"name": "blind_grasp", "sensors": {"phase_oracle": False}}
    (run / "config.json").write_text(json.dumps(config))
    assert export_policy(run, tmp_path / "p.npz").is_file()  # blind: exported


def test_export_refuses_what_it_cannot_write(tmp_path):
    with pytest.raises(InputError, match="does not exist"):
        export_policy(tmp_path / "nope", tmp_path / "p.npz")
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match="no checkpoint"):
        export_policy(tmp_path / "empty", tmp_path / "p.npz")


def _random_rotations(key, n):
    """n rotation matrices (n, 3, 3) with a little noise on top (not exact rotations)."""
    q, r = jnp.linalg.qr(jax.random.normal(key, (n, 3, 3)))
    q = q * jnp.sign(jnp.diagonal(r, axis1=-2, axis2=-1))[..., None, :]
    q = q * jnp.sign(jnp.linalg.det(q))[:, None, None]
    return q + 0.02 * jax.random.normal(jax.random.fold_in(key, 1), q.shape)


@pytest.mark.parametrize("residual", [True, False])
def test_numpy_policy_with_mapper_matches_jax_over_1000_steps(tmp_path, residual):
    from jaxiil.reality import mapper as mp

    cfg = NetworkConfig(gru_sizes=(16, 8), mlp_hidden=(16,))
    nets = Networks(obs_dim=36, act_dim=4, cfg=cfg)
    params = nets.init_actor(jax.random.key(0))
    spec = mp.MapperSpec(36, (12, 6), residual=residual, project_rotations=True)
    # a trained mapper is not the identity: perturb every weight, the zero output layer too
    mparams = jax.tree.map(
        lambda x: x + 0.05 * jax.random.normal(jax.random.key(7), x.shape),
        mp.init_params(spec, jax.random.key(4)),
    )
    mp.save_mapper(tmp_path / "mapper.npz", spec, mparams)
    network = {
        "obs_dim": 36,
        "act_dim": 4,
        "gru_sizes": [16, 8],
        "mlp_hidden": [16],
        "activation": "relu",
        "prev_action": False,
    }
    entry, marrays = export_mapper_entry(tmp_path / "mapper.npz")
    header = {**policy_header(network, {"run": "test"}), "mapper": entry}
    path = write_policy_npz(
        tmp_path / "p.npz", header, {**policy_arrays(params, network), **marrays}
    )
    obs = np.asarray(_random_rotations(jax.random.key(1), 4000).reshape(1000, 36), np.float32)

    def step(carry, o):
        hm, ha = carry
        hm, mapped = mp.step(spec, mparams, hm, o[None])
        ha, (mean, _) = nets.actor_step(params, ha, mapped)
        return (hm, ha), (distributions.mode(mean)[0], mapped[0])

    init = (mp.zero_carry(spec, (1,)), nets.zero_state((1,)).actor)
    _, (jax_actions, jax_mapped) = jax.lax.scan(step, init, jnp.asarray(obs))
    policy = NumpyPolicy.from_file(path)
    assert policy.has_mapper
    policy.reset()
    np_mapped = np.zeros_like(obs)
    np_actions = np.zeros((1000, 4), np.float32)
    for k, o in enumerate(obs):
        np_actions[k] = policy.step(o)
        np_mapped[k] = policy.last_mapped_obs
    assert np.abs(np_mapped - obs).max() > 0.05  # the mapper changes the observations
    blocks = np_mapped.reshape(-1, 3, 3)  # and gives rotations
    np.testing.assert_allclose(
        blocks @ blocks.transpose(0, 2, 1), np.broadcast_to(np.eye(3), blocks.shape), atol=1e-5
    )
    np.testing.assert_allclose(np_mapped, np.asarray(jax_mapped), atol=1e-5)
    assert np.abs(jax_actions).max() > 0.1
    np.testing.assert_allclose(np_actions, np.asarray(jax_actions), atol=1e-5)


def test_export_includes_the_runs_mapper(tmp_path):
    from jaxiil.reality import mapper as mp

    cfg = make_cfg(loop={"exploration_iters": 3})
    program.train(cfg, tmp_path / "run", ("exploration",))
    spec = mp.MapperSpec(2, (4,), residual=True, project_rotations=False)
    mparams = jax.tree.map(lambda x: x + 0.2, mp.init_params(spec, jax.random.key(0)))
    mp.save_mapper(tmp_path / "run" / "mapper.npz", spec, mparams)
    out = export_policy(tmp_path / "run", tmp_path / "policy.npz")
    header, arrays = read_policy_npz(out)
    assert header["mapper"] == {"gru_sizes": [4], "residual": True, "project_rotations": False}
    np.testing.assert_array_equal(arrays["mapper/out/w"], np.full((4, 2), 0.2, np.float32))
    plain, _ = read_policy_npz(
        export_policy(tmp_path / "run", tmp_path / "plain.npz", include_mapper=False)
    )
    assert plain["mapper"] is None
    # the numpy policy maps, then acts: the same actions as the actor on the mapped inputs
    obs = np.asarray(jax.random.normal(jax.random.key(2), (30, 2)), np.float32)
    mapped = np.asarray(mp.map_sequence(spec, mparams, jnp.asarray(obs)[:, None], project=False))
    network = json.loads((tmp_path / "run/exploration/network.json").read_text())
    params, _ = restore_actor(tmp_path / "run/exploration/checkpoints")
    nets = Networks(network["obs_dim"], network["act_dim"], cfg.network)
    policy = NumpyPolicy.from_file(out)
    policy.reset()
    np.testing.assert_allclose(
        policy.run(obs), _flax_actions(nets, params, jnp.asarray(mapped[:, 0])), atol=1e-5
    )
    # a mapper of another observation size is refused, by name
    mp.save_mapper(
        tmp_path / "m36.npz",
        mp.MapperSpec(36, (4,)),
        mp.init_params(mp.MapperSpec(36, (4,)), jax.random.key(0)),
    )
    with pytest.raises(InputError, match="maps 36 observations"):
        export_policy(tmp_path / "run", tmp_path / "bad.npz", mapper=tmp_path / "m36.npz")


def test_export_command_errors(tmp_path, capsys):
    from jaxiil.cli import main

    assert main(["export", "--run", str(tmp_path / "nope"), "--out", str(tmp_path / "p.npz")]) == 2
    assert "does not exist" in capsys.readouterr().err
    with pytest.raises(SystemExit):  # argparse: --mapper and --no-mapper exclude each other
        main(["export", "--run", "x", "--out", "y", "--mapper", "m", "--no-mapper"])
