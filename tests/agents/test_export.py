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
    cfg = NetworkConfig(gru_sizes=(16, 8), mlp_hidden=(16,), activation=activation,
                        prev_action=prev_action)
    nets = Networks(obs_dim=5, act_dim=3, cfg=cfg)
    params = nets.init_actor(jax.random.key(0))
    network = {"obs_dim": 5, "act_dim": 3, "gru_sizes": [16, 8], "mlp_hidden": [16],
               "activation": activation, "prev_action": prev_action}
    path = write_policy_npz(tmp_path / "p.npz", policy_header(network, {"run": "test"}),
                            policy_arrays(params, network))
    obs = np.asarray(jax.random.normal(jax.random.key(1), (1000, 5)), np.float32)
    policy = NumpyPolicy.from_file(path)
    policy.reset()
    np_actions = policy.run(obs)
    flax_actions = _flax_actions(nets, params, jnp.asarray(obs))
    assert np.abs(flax_actions).max() > 0.1  # non-trivial actions
    np.testing.assert_allclose(np_actions, flax_actions, atol=1e-5)


def test_export_of_a_trained_run(tmp_path):
    cfg = make_cfg(loop={"exploration_iters": 3})
    program.train(cfg, tmp_path / "run", ("exploration",))
    out = export_policy(tmp_path / "run", tmp_path / "policy.npz")
    header, _ = read_policy_npz(out)
    assert header["source"]["stage"] == "exploration" and header["source"]["step"] == 3
    assert header["gru_sizes"] == [16] and header["obs_dim"] == 2 and header["act_dim"] == 1
    network = json.loads((tmp_path / "run/exploration/network.json").read_text())
    params, _ = restore_actor(tmp_path / "run/exploration/checkpoints")
    nets = Networks(network["obs_dim"], network["act_dim"], cfg.network)
    obs = np.asarray(jax.random.normal(jax.random.key(2), (50, 2)), np.float32)
    policy = NumpyPolicy.from_file(out)
    policy.reset()
    np.testing.assert_allclose(policy.run(obs), _flax_actions(nets, params, jnp.asarray(obs)),
                               atol=1e-5)


def test_export_refuses_what_it_cannot_write(tmp_path):
    with pytest.raises(InputError, match="does not exist"):
        export_policy(tmp_path / "nope", tmp_path / "p.npz")
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match="no checkpoint"):
        export_policy(tmp_path / "empty", tmp_path / "p.npz")
