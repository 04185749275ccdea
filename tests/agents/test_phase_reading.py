"""The auxiliary phase head (iil.phase_reading_weight, jaxiil.agents.phase_reading)."""

from __future__ import annotations

import csv
import json
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from jaxiil.agents import phase_reading, program
from jaxiil.agents.checkpoint import restore_actor
from jaxiil.agents.config import NetworkConfig, config_from_dict
from jaxiil.agents.envs import make_env
from jaxiil.agents.export import export_policy
from jaxiil.agents.losses import make_losses
from jaxiil.agents.networks import Networks, unroll
from jaxiil.agents.train import init_learner, make_context
from jaxiil.deploy.policy import NumpyPolicy
from jaxiil.errors import InputError

from .conftest import make_cfg
from .test_export import _flax_actions
from .test_losses import _random_batch


def test_reading_loss_is_the_binary_cross_entropy_over_the_valid_steps():
    logit = jnp.array([0.0, 2.0, -1.5, 3.0, -0.5])
    phase = jnp.array([1, 1, 0, 0, 1])
    valid = jnp.array([1.0, 1.0, 1.0, 1.0, 0.0])
    loss, m = phase_reading.reading_loss(logit, phase, valid)
    p = 1.0 / (1.0 + np.exp(-np.asarray(logit, np.float64)))
    y = np.asarray(phase, np.float64)
    bce = -(y * np.log(p) + (1 - y) * np.log(1 - p))
    np.testing.assert_allclose(float(loss), bce[:4].mean(), rtol=1e-6)
    # logit 0 is p = 0.5: log 2, whatever the phase
    zero, _ = phase_reading.reading_loss(jnp.zeros(3), jnp.array([0, 1, 1]), jnp.ones(3))
    np.testing.assert_allclose(float(zero), np.log(2.0), rtol=1e-6)
    # read right: step 2 (p < 0.5, phase 0) before; step 1 (p > 0.5, phase 1) after, of the
    # valid ones (step 0 sits at p = 0.5 and reads as before, wrongly; step 4 is not valid)
    assert float(m["phase_read_before"]) == 0.5 and float(m["phase_read_after"]) == 0.5
    # the gradient is (sigmoid(l) - y) / n_valid on the valid steps, nothing on the others
    grad = jax.grad(lambda x: phase_reading.reading_loss(x, phase, valid)[0])(logit)
    np.testing.assert_allclose(np.asarray(grad), (p - y) * np.asarray(valid) / 4, atol=1e-7)
    # no step of a phase in the batch: its share is NaN, not a made-up 0 or 1 (p = 0.5 reads
    # as before the contact)
    _, m = phase_reading.reading_loss(jnp.zeros(2), jnp.zeros(2, jnp.int32), jnp.ones(2))
    assert np.isnan(float(m["phase_read_after"])) and float(m["phase_read_before"]) == 1.0


def _onset_sequences(key, batch: int, length: int, pulse: bool):
    """Inputs (T, B, 3) of noise with, where `pulse`, a 1 in component 0 at the onset step
    t0 ~ U{2..13} alone; the phase (T, B) is 1 from t0 on. The onset is seen once, as the
    first touch is; a reader must hold it in its recurrent state."""
    k_t0, k_x = jax.random.split(key)
    t0 = jax.random.randint(k_t0, (batch,), 2, 14)
    t = jnp.arange(length)[:, None]
    xs = 0.1 * jax.random.normal(k_x, (length, batch, 3))
    if pulse:
        xs = xs.at[..., 0].add((t == t0).astype(jnp.float32))
    return xs, (t >= t0).astype(jnp.int32)


def _train_reader(pulse: bool):
    """A 16-unit GRU actor with a phase head, trained on the reading loss alone; returns the
    share of held-out steps it reads right."""
    nets = Networks(3, 2, NetworkConfig(gru_sizes=(16,), mlp_hidden=(16,)))
    params = phase_reading.attach(nets.init_actor(jax.random.key(0)), jax.random.key(1), 16)
    length, batch = 16, 64
    zero = nets.zero_state((batch,)).actor
    no_reset = jnp.zeros((length, batch), bool)

    def loss(p, xs, phase):
        _, carries, _ = unroll(partial(nets.actor_step, p), zero, xs, no_reset)
        logit = phase_reading.logits(p, carries[-1])
        return phase_reading.reading_loss(logit, phase, jnp.ones_like(logit))

    tx = optax.adam(1e-2)

    @jax.jit
    def train(params):
        def step(carry, k):
            p, opt = carry
            xs, phase = _onset_sequences(k, batch, length, pulse)
            grads, _ = jax.grad(loss, has_aux=True)(p, xs, phase)
            upd, opt = tx.update(grads, opt, p)
            return (optax.apply_updates(p, upd), opt), None

        keys = jax.random.split(jax.random.key(2), 400)
        return jax.lax.scan(step, (params, tx.init(params)), keys)[0][0]

    trained = train(params)
    xs, phase = _onset_sequences(jax.random.key(3), batch, length, pulse)
    _, m = loss(trained, xs, phase)
    n_after = float(phase.sum())
    n_before = phase.size - n_after
    return (float(m["phase_read_before"]) * n_before + float(m["phase_read_after"]) * n_after) / (
        phase.size
    )


def test_the_head_teaches_the_recurrent_state_to_hold_a_touch_seen_once():
    """With the onset visible at one step, the trained reader reads nearly every step right;
    with nothing to see, it can do no better than a clock. The clock's best for t0 ~ U{2..13}
    over 16 steps reads step t right with max(P(t0 <= t), 1 - P(t0 <= t)): 13/16 = 0.8125."""
    seen = _train_reader(pulse=True)
    unseen = _train_reader(pulse=False)
    print(f"phase read right: {seen:.3f} with the onset seen, {unseen:.3f} without")
    assert seen > 0.97, seen
    assert unseen < 0.8125 + 0.04, unseen


def test_the_actor_loss_trains_the_head_and_the_gru_only_with_a_weight():
    """With the weight the reading's gradient reaches the head and the GRU; without, the
    actor loss never reads the head (its gradient is exactly zero) and reports no reading."""
    grads = {}
    for weight in (0.0, 1.0):
        cfg = make_cfg(iil={"phase_reading_weight": weight})
        nets = Networks(obs_dim=3, act_dim=2, cfg=cfg.network)
        actor = phase_reading.attach(nets.init_actor(jax.random.key(0)), jax.random.key(5), 16)
        critic = nets.init_critics(jax.random.key(1))
        batch = _random_batch(nets, cfg, jax.random.key(2))
        prepare, _, actor_loss, _ = make_losses(nets, cfg, "iil")
        pre = prepare(actor, critic, critic, actor, batch)
        masks = (batch.valid * (batch.phase == 0), batch.valid * (batch.phase == 1))
        g, (metrics, _) = jax.grad(actor_loss, has_aux=True)(
            actor, critic, pre, jnp.log(0.1), batch, masks, jax.random.key(4)
        )
        grads[weight] = (g, metrics)
    g0, m0 = grads[0.0]
    g1, m1 = grads[1.0]
    assert "phase_reading_loss" not in m0
    assert all(float(jnp.abs(x).max()) == 0.0 for x in jax.tree.leaves(g0["phase_reader"]))
    assert float(m1["phase_reading_loss"]) > 0.1  # an untrained head on random phases
    assert all(float(jnp.abs(x).max()) > 0.0 for x in jax.tree.leaves(g1["phase_reader"]))
    # the reading moves the GRU beyond what the rest of the actor loss asks of it
    gru = lambda g: g["params"]["gru0"]["w_x"]  # noqa: E731
    assert float(jnp.abs(gru(g1) - gru(g0)).max()) > 1e-6


def test_only_the_iil_stage_of_a_reading_config_carries_a_head():
    cfg = make_cfg(iil={"phase_reading_weight": 0.5})
    env = make_env(cfg.env.name, cfg.env.kwargs)
    for stage, has_head in (("exploration", False), ("iil", True)):
        learner = init_learner(make_context(cfg, env, stage), jax.random.key(0))
        assert ("phase_reader" in learner.actor_params) == has_head, stage
    plain = init_learner(make_context(make_cfg(), env, "iil"), jax.random.key(0))
    assert set(plain.actor_params) == {"params"}  # old runs' trees are unchanged
    # an actor started from the reference's weights gets a fresh head of its own
    started = make_cfg(iil={"phase_reading_weight": 0.5, "init_from_reference": True})
    reference = init_learner(make_context(started, env, "exploration"), jax.random.key(1))
    learner = init_learner(
        make_context(started, env, "iil"), jax.random.key(0), reference.actor_params
    )
    assert set(learner.actor_params) == {"params", "phase_reader"}
    assert learner.actor_params["phase_reader"]["kernel"].shape == (16,)


@pytest.mark.parametrize(
    "iil, network, named",
    [
        ({"phase_reading_weight": -1.0}, {}, "iil.phase_reading_weight"),
        ({"phase_reading_weight": 1.0}, {"gru_sizes": []}, "iil.phase_reading_weight"),
    ],
)
def test_a_bad_reading_weight_is_named(iil, network, named):
    with pytest.raises(InputError, match=named):
        config_from_dict({"iil": iil, "network": network})


def test_a_reading_run_trains_logs_the_reading_and_exports_a_blind_actor(tmp_path):
    """The memory task's phase is 1 at its last step: the run logs the reading each update,
    and the exported actor is the checkpoint's actor without its head."""
    cfg = make_cfg(iil={"phase_reading_weight": 1.0}, loop={"exploration_iters": 3})
    program.train(cfg, tmp_path / "run")
    with (tmp_path / "run/iil/metrics.csv").open(newline="") as f:
        rows = [r for r in csv.DictReader(f) if r["updates"] != "0"]
    assert rows and all(float(r["phase_reading_loss"]) > 0 for r in rows)
    actor, _ = restore_actor(tmp_path / "run/iil/checkpoints")
    assert set(actor) == {"params", "phase_reader"}
    out = export_policy(tmp_path / "run", tmp_path / "policy.npz")
    assert_exported_acts_as(actor, cfg, tmp_path / "run", out)


def assert_exported_acts_as(actor, cfg, run_dir, policy_file):
    """The numpy policy of `policy_file` acts as the flax `actor` of the run's iil stage along
    20 random observations."""
    network = json.loads((run_dir / "iil/network.json").read_text())
    nets = Networks(network["obs_dim"], network["act_dim"], cfg.network)
    obs = np.asarray(jax.random.normal(jax.random.key(2), (20, network["obs_dim"])), np.float32)
    policy = NumpyPolicy.from_file(policy_file)
    policy.reset()
    np.testing.assert_allclose(
        policy.run(obs), _flax_actions(nets, actor, jnp.asarray(obs)), atol=1e-5
    )
