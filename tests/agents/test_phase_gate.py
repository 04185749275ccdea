"""The grasp head gated by the phase reading (iil.phase_gate, jaxiil.agents.phase_gate)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxiil.agents import phase_gate, phase_reading, program
from jaxiil.agents.checkpoint import restore_actor
from jaxiil.agents.config import NetworkConfig, config_from_dict
from jaxiil.agents.envs import make_env
from jaxiil.agents.export import export_policy, policy_arrays
from jaxiil.agents.losses import make_losses
from jaxiil.agents.networks import Networks
from jaxiil.agents.train import init_learner, make_context
from jaxiil.deploy.policy import NumpyPolicy
from jaxiil.deploy.policy_format import read_policy_npz, write_policy_npz
from jaxiil.errors import InputError

from .conftest import make_cfg
from .test_export import _flax_actions
from .test_losses import _random_batch
from .test_phase_reading import assert_exported_acts_as

H = 8


def _nets():
    return Networks(5, 3, NetworkConfig(gru_sizes=(H, H), mlp_hidden=(H,)))


def _gated(nets, bias: float | None = None, grasp_shift: float = 0.3):
    """A gated actor whose grasp head differs from its search head by `grasp_shift` on every
    weight; `bias` (if given) pins the phase head's logit (a zero kernel)."""
    params = phase_gate.attach(
        phase_reading.attach(nets.init_actor(jax.random.key(0)), jax.random.key(1), H), 1
    )
    params = {**params, "grasp_head": jax.tree.map(lambda a: a + grasp_shift, params["grasp_head"])}
    if bias is not None:
        params = {
            **params,
            "phase_reader": {"kernel": jnp.zeros((H,)), "bias": jnp.asarray(bias, jnp.float32)},
        }
    return params


def _with_head(params, head):
    """Ungated actor parameters whose MLP head is `head`."""
    return {"params": {**params["params"], **head}}


def _step(nets, params):
    carry = nets.zero_state((4,)).actor
    x = jax.random.normal(jax.random.key(2), (4, nets.input_dim))
    return nets.actor_step(params, carry, x)


def test_a_fresh_gated_actor_is_the_ungated_one_whatever_the_gate_reads():
    nets = _nets()
    plain = nets.init_actor(jax.random.key(0))
    for bias in (-3.0, 0.0, 3.0):
        gated = _gated(nets, bias, grasp_shift=0.0)
        assert set(gated) == {"params", "phase_reader", "grasp_head"}
        _, (mean, log_std) = _step(nets, gated)
        _, (mean0, log_std0) = _step(nets, plain)
        # equal up to the rounding of (1 - p) a + p a in float32
        np.testing.assert_allclose(np.asarray(mean), np.asarray(mean0), rtol=1e-6, atol=1e-7)
        np.testing.assert_allclose(np.asarray(log_std), np.asarray(log_std0), rtol=1e-6)


def test_the_gate_selects_the_search_head_before_the_touch_the_grasp_head_after_and_mixes():
    """At a sure reading (logit -30 or +30) the actor is its search head or its grasp head
    alone, as ungated actors with that head; at p = 0.5 it is their mean, in mean and log-std."""
    nets = _nets()
    gated = _gated(nets)
    search = _step(nets, _with_head(gated, {}))[1]
    grasp = _step(nets, _with_head(gated, gated["grasp_head"]))[1]
    assert float(jnp.abs(search[0] - grasp[0]).max()) > 0.1  # the heads differ
    for bias, want in ((-30.0, search), (30.0, grasp)):
        got = _step(nets, _gated(nets, bias))[1]
        for g, w in zip(got, want, strict=True):
            np.testing.assert_allclose(np.asarray(g), np.asarray(w), atol=1e-6)
    half = _step(nets, _gated(nets, 0.0))[1]
    for g, s, r in zip(half, search, grasp, strict=True):
        np.testing.assert_allclose(np.asarray(g), 0.5 * np.asarray(s + r), atol=1e-6)


def test_the_action_trains_the_head_the_gate_picks_and_never_the_gate():
    """The gradient of the action reaches the phase head not at all, the search head only
    where the gate reads 'before' and the grasp head only where it reads 'after'."""
    nets = _nets()

    def grads(bias):
        loss = lambda p: jnp.sum(_step(nets, p)[1][0] ** 2)  # noqa: E731
        return jax.grad(loss)(_gated(nets, bias))

    size = lambda tree: max(float(jnp.abs(x).max()) for x in jax.tree.leaves(tree))  # noqa: E731
    for bias in (-30.0, 0.0, 30.0):
        g = grads(bias)
        assert size(g["phase_reader"]) == 0.0, bias
    before, after = grads(-30.0), grads(30.0)
    assert size(before["grasp_head"]["mean"]) < 1e-9 < size(before["params"]["mean"])
    assert size(after["params"]["mean"]) < 1e-9 < size(after["grasp_head"]["mean"])
    # the GRU serves both heads: it learns from whichever acts
    assert size(before["params"]["gru0"]) > 0 and size(after["params"]["gru0"]) > 0


def test_the_phase_loss_alone_trains_the_gate_in_the_actor_loss():
    cfg = make_cfg(iil={"phase_reading_weight": 1.0, "phase_gate": True})
    nets = Networks(obs_dim=3, act_dim=2, cfg=cfg.network)
    hidden, layers = cfg.network.gru_sizes[-1], len(cfg.network.mlp_hidden)
    actor = phase_reading.attach(nets.init_actor(jax.random.key(0)), jax.random.key(5), hidden)
    actor = phase_gate.attach(actor, layers)
    critic = nets.init_critics(jax.random.key(1))
    batch = _random_batch(nets, cfg, jax.random.key(2))
    prepare, _, actor_loss, _ = make_losses(nets, cfg, "iil")
    pre = prepare(actor, critic, critic, actor, batch)
    masks = (batch.valid * (batch.phase == 0), batch.valid * (batch.phase == 1))

    def reading_only(head):
        p = {**actor, "phase_reader": head}
        _, (m, _) = actor_loss(p, critic, pre, jnp.log(0.1), batch, masks, jax.random.key(4))
        return m["phase_reading_loss"]

    g_all, (metrics, _) = jax.grad(actor_loss, has_aux=True)(
        actor, critic, pre, jnp.log(0.1), batch, masks, jax.random.key(4)
    )
    g_reading = jax.grad(reading_only)(actor["phase_reader"])
    assert "phase_reading_loss" in metrics
    # the whole actor loss moves the gate exactly as its phase loss does (weight 1)
    for name in ("kernel", "bias"):
        np.testing.assert_allclose(
            np.asarray(g_all["phase_reader"][name]), np.asarray(g_reading[name]), atol=1e-7
        )
    assert all(float(jnp.abs(x).max()) > 0 for x in jax.tree.leaves(g_all["grasp_head"]))


def test_only_the_iil_stage_of_a_gated_config_has_the_grasp_head():
    cfg = make_cfg(iil={"phase_reading_weight": 0.5, "phase_gate": True})
    env = make_env(cfg.env.name, cfg.env.kwargs)
    for stage, keys in (
        ("exploration", {"params"}),
        ("iil", {"params", "phase_reader", "grasp_head"}),
    ):
        learner = init_learner(make_context(cfg, env, stage), jax.random.key(0))
        assert set(learner.actor_params) == keys, stage
    head = learner.actor_params["grasp_head"]
    for name in phase_gate.head_names(len(cfg.network.mlp_hidden)):
        for leaf in ("kernel", "bias"):
            np.testing.assert_array_equal(
                np.asarray(head[name][leaf]), np.asarray(learner.actor_params["params"][name][leaf])
            )
    with pytest.raises(ValueError, match="phase head first"):
        phase_gate.attach({"params": learner.actor_params["params"]}, 1)


def test_a_gate_without_a_phase_head_is_refused_naming_both_keys():
    with pytest.raises(InputError, match=r"iil\.phase_gate.*iil\.phase_reading_weight"):
        config_from_dict({"iil": {"phase_gate": True}})


def _network_header(nets):
    c = nets.cfg
    return {
        "obs_dim": nets.obs_dim,
        "act_dim": nets.act_dim,
        "gru_sizes": list(c.gru_sizes),
        "mlp_hidden": list(c.mlp_hidden),
        "activation": c.activation,
        "prev_action": c.prev_action,
    }


def test_the_numpy_policy_runs_the_gate_as_flax_does(tmp_path):
    """A gated actor exported to format version 2 acts as the flax actor over 300 steps,
    including the steps where its reading crosses from one head to the other."""
    nets = _nets()
    gated = _gated(nets)
    # a phase head that reads component 0 of the state: the reading crosses 0.5 in the run
    gated = {**gated, "phase_reader": {"kernel": 4.0 * jnp.eye(H)[0], "bias": jnp.zeros(())}}
    network = _network_header(nets)
    header = {**network, "mapper": None, "phase_gate": True, "source": {}}
    path = write_policy_npz(tmp_path / "p.npz", header, policy_arrays(gated, network))
    read, _ = read_policy_npz(path)
    assert read["version"] == 2 and read["phase_gate"] is True
    obs = np.asarray(jax.random.normal(jax.random.key(3), (300, 5)), np.float32)
    policy = NumpyPolicy.from_file(path)
    policy.reset()
    readings = []
    for o in obs:
        policy.step(o)
        readings.append(policy.last_phase_reading)
    assert min(readings) < 0.4 and max(readings) > 0.6
    policy.reset()
    np.testing.assert_allclose(
        policy.run(obs), _flax_actions(nets, gated, jnp.asarray(obs)), atol=2e-5
    )


def test_a_header_whose_gate_and_version_disagree_is_refused(tmp_path):
    nets = _nets()
    network = _network_header(nets)
    arrays = policy_arrays(_gated(nets), network)
    header = {**network, "mapper": None, "source": {}}
    with pytest.raises(InputError, match=r"'phase_gate' is true in a version 1 file"):
        write_policy_npz(tmp_path / "a.npz", {**header, "phase_gate": True, "version": 1}, arrays)
    with pytest.raises(InputError, match=r"'phase_gate' is false in a version 2 file"):
        write_policy_npz(tmp_path / "b.npz", {**header, "version": 2}, arrays)
    # an ungated header implies no gate arrays: the extra ones are named, nothing written
    with pytest.raises(InputError, match="actor/grasp/mean/w"):
        write_policy_npz(tmp_path / "c.npz", header, arrays)
    assert not any(tmp_path.iterdir())


def test_a_gated_run_trains_and_exports_its_gate(tmp_path):
    cfg = make_cfg(
        iil={"phase_reading_weight": 1.0, "phase_gate": True}, loop={"exploration_iters": 3}
    )
    program.train(cfg, tmp_path / "run")
    actor, _ = restore_actor(tmp_path / "run/iil/checkpoints")
    assert set(actor) == {"params", "phase_reader", "grasp_head"}
    # the two heads have parted: training moved them by different gradients
    moved = [
        float(jnp.abs(actor["grasp_head"][n]["kernel"] - actor["params"][n]["kernel"]).max())
        for n in ("mean", "log_std")
    ]
    assert max(moved) > 0
    out = export_policy(tmp_path / "run", tmp_path / "policy.npz")
    header, _ = read_policy_npz(out)
    assert header["version"] == 2 and header["phase_gate"] is True
    assert_exported_acts_as(actor, cfg, tmp_path / "run", out)
