"""The fine-tuning anchor (`finetune` section): the actor loss term that pulls the fine-tuned
actor's deterministic action towards a frozen actor's, on the transitions after the first
contact (`anchor_phases: grasp`) or on all of them.

Checked on synthetic windows: the term is zero for the anchor itself and grows when the actor
moves off it; its gradient alone brings the actor back on the transitions it covers; its mask
is exactly the valid phase-1 transitions (or every valid one); and a bad `finetune` key is named.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from jaxiil.agents import replay
from jaxiil.agents.config import config_from_dict
from jaxiil.agents.losses import action_gap, anchor_mask, make_batch, make_losses, unroll_window
from jaxiil.agents.networks import Networks
from jaxiil.errors import InputError

from .conftest import make_cfg

B = 6  # windows in a batch


def _anchored(phases="grasp", **over):
    """Config (only the anchor in the actor loss), networks, anchor actor, critics."""
    cfg = make_cfg(
        iil={"grasp_weight": 0.0, "exploration_weight": 0.0},
        finetune={"anchor_weight": 1.0, "anchor_phases": phases},
        **over,
    )
    nets = Networks(obs_dim=3, act_dim=2, cfg=cfg.network, anchored=True)
    # large, history-dependent actions, so that the gap of a perturbed actor is not tiny
    anchor = jax.tree_util.tree_map_with_path(
        lambda p, x: 3.0 * x if "mean" in jax.tree_util.keystr(p) else x,
        nets.init_actor(jax.random.key(10)),
    )
    return cfg, nets, anchor, nets.init_critics(jax.random.key(1))


def _batch(nets, cfg, key, phase=None, valid=None):
    """Random windows (B of them); the anchor's stored start state is the actor's, as in a
    collection where the two are the same network (and the start of a fine-tuning)."""
    length = cfg.seq_len
    ks = jax.random.split(key, 5)
    seq = replay.empty_transitions((B, length), nets.obs_dim, nets.act_dim)
    if phase is None:  # the contact at a random step of each window
        first = jax.random.randint(ks[3], (B, 1), 0, length)
        phase = (jnp.arange(length)[None] >= first).astype(jnp.int32)
    seq = seq.replace(
        obs=jax.random.normal(ks[0], (B, length, nets.obs_dim)),
        next_obs=jax.random.normal(ks[1], (B, length, nets.obs_dim)),
        action=jax.random.uniform(ks[2], (B, length, nets.act_dim), minval=-1, maxval=1),
        phase=phase,
        reset=jnp.zeros((B, length), bool).at[:, length // 2].set(True),
        valid=jnp.ones((B, length)) if valid is None else valid,
    )
    start = jax.tree.map(lambda x: jax.random.normal(ks[4], x.shape), nets.zero_state((B,)))
    start = start.replace(anchor=start.actor)
    return make_batch(nets, cfg, "iil", seq, start)


def _loss(cfg, nets, critic):
    """anchor loss metrics of `actor` against `anchor` on `batch`, and its gradient."""
    prepare, _, actor_loss, _ = make_losses(nets, cfg, "iil")

    def loss(actor, anchor, batch, pre=None):
        if pre is None:
            pre = prepare(actor, critic, critic, actor, batch, anchor)
        zero = jnp.zeros_like(batch.valid)
        total, (metrics, _) = actor_loss(
            actor, critic, pre, jnp.log(0.1), batch, (zero, batch.valid), jax.random.key(3)
        )
        return total, metrics

    return prepare, jax.jit(jax.value_and_grad(loss, has_aux=True))


def _gaps(nets, cfg, actor, anchor, batch):
    """(T, B) the action gap of each trained step, each actor from its own start state."""
    burn = cfg.replay.burn_in
    _, (m, _) = unroll_window(nets.actor_step, actor, batch.start.actor, batch, burn)
    _, (a, _) = unroll_window(nets.actor_step, anchor, batch.start.anchor, batch, burn)
    return action_gap(m, a)


def _perturbed(params, key, scale=0.3):
    leaves, tree = jax.tree.flatten(params)
    keys = jax.random.split(key, len(leaves))
    return jax.tree.unflatten(
        tree, [x + scale * jax.random.normal(k, x.shape) for x, k in zip(leaves, keys, strict=True)]
    )


def test_the_anchor_is_zero_on_itself_and_pulls_a_moved_actor_back_on_post_contact_steps():
    cfg, nets, anchor, critic = _anchored()
    _, loss = _loss(cfg, nets, critic)
    batch = _batch(nets, cfg, jax.random.key(2))
    (total, metrics), grads = loss(anchor, anchor, batch)
    assert abs(float(metrics["actor_anchor_loss"])) < 1e-10
    assert abs(float(total)) < 1e-10  # the anchor is all there is in this actor loss
    assert max(float(jnp.abs(g).max()) for g in jax.tree.leaves(grads)) < 1e-6

    moved = _perturbed(anchor, jax.random.key(4))
    post = np.asarray(batch.valid * (batch.phase == 1))
    gap0 = np.asarray(_gaps(nets, cfg, moved, anchor, batch))
    (_, metrics), _ = loss(moved, anchor, batch)
    # the loss is the mean gap over the post-contact steps, each actor on its own state
    want = (gap0 * post).sum() / post.sum()
    assert want > 1e-3
    np.testing.assert_allclose(float(metrics["actor_anchor_loss"]), want, rtol=1e-5)
    assert 0 < float(metrics["anchored_share"]) < 1

    tx = optax.adam(3e-2)

    @jax.jit
    def descend(actor):
        def step(carry, _):
            actor, opt = carry
            _, g = loss(actor, anchor, batch)
            upd, opt = tx.update(g, opt, actor)
            return (optax.apply_updates(actor, upd), opt), None

        return jax.lax.scan(step, (actor, tx.init(actor)), None, length=40)[0][0]

    gap1 = np.asarray(_gaps(nets, cfg, descend(moved), anchor, batch))
    print(f"anchor: post-contact gap {want:.4f} -> {(gap1 * post).sum() / post.sum():.4f}")
    assert (gap1 * post).sum() < 0.5 * (gap0 * post).sum()


def test_pre_contact_steps_give_the_grasp_anchor_no_gradient_and_the_all_anchor_one():
    """The same windows with their pre-contact steps dropped (invalid): the grasp anchor's
    loss and gradient are unchanged, the all-steps anchor's are not."""
    for phases, same in (("grasp", True), ("all", False)):
        cfg, nets, anchor, critic = _anchored(phases)
        _, loss = _loss(cfg, nets, critic)
        moved = _perturbed(anchor, jax.random.key(4))
        batch = _batch(nets, cfg, jax.random.key(2))
        dropped = batch.replace(valid=batch.valid * (batch.phase == 1))
        (_, m_full), g_full = loss(moved, anchor, batch)
        (_, m_drop), g_drop = loss(moved, anchor, dropped)
        diff = max(
            float(jnp.abs(a - b).max())
            for a, b in zip(jax.tree.leaves(g_full), jax.tree.leaves(g_drop), strict=True)
        )
        scale = max(float(jnp.abs(a).max()) for a in jax.tree.leaves(g_full))
        assert scale > 1e-4
        if same:
            assert diff <= 1e-6 * scale, (phases, diff, scale)
            np.testing.assert_allclose(
                float(m_full["actor_anchor_loss"]), float(m_drop["actor_anchor_loss"]), rtol=1e-6
            )
        else:
            assert diff > 1e-3 * scale, (phases, diff, scale)


@pytest.mark.parametrize("phases", ["grasp", "all"])
def test_only_the_masked_transitions_count(phases):
    """A synthetic batch whose anchor output differs from the actor's at one step at a time:
    the loss is that step's gap over the number of masked steps where the mask holds it
    (valid, and phase 1 for `grasp`), and exactly zero elsewhere."""
    cfg, nets, anchor, critic = _anchored(phases, replay={"burn_in": 0})
    prepare, loss = _loss(cfg, nets, critic)
    length = cfg.seq_len
    phase = jnp.tile((jnp.arange(length) >= 3).astype(jnp.int32), (B, 1))
    valid = jnp.ones((B, length)).at[0].set(0.0)  # a padding window
    batch = _batch(nets, cfg, jax.random.key(2), phase=phase, valid=valid)
    pre = prepare(anchor, critic, critic, anchor, batch, anchor)
    mask = np.asarray(anchor_mask(batch.phase, batch.valid, phases))
    want_mask = np.asarray(batch.valid) * (
        (np.asarray(batch.phase) == 1) if phases == "grasp" else 1.0
    )
    np.testing.assert_array_equal(mask, want_mask)
    assert 0 < mask.sum() < mask.size
    offset = jnp.array([0.7, -0.4])
    for t, b in ((1, 2), (5, 3), (5, 0), (2, 0)):  # pre-contact, post, padding post, padding pre
        moved = pre.replace(anchor_mean=pre.anchor_mean.at[t, b].add(offset))
        (_, metrics), _ = loss(anchor, anchor, batch, moved)
        gap = float(action_gap(pre.anchor_mean[t, b], moved.anchor_mean[t, b]))
        want = gap / mask.sum() if mask[t, b] else 0.0
        assert gap > 1e-3
        np.testing.assert_allclose(float(metrics["actor_anchor_loss"]), want, rtol=1e-5, atol=1e-9)


def test_anchor_mask_values():
    phase = jnp.array([[0, 1], [1, 1]])
    valid = jnp.array([[1.0, 1.0], [0.0, 1.0]])
    np.testing.assert_array_equal(anchor_mask(phase, valid, "grasp"), [[0, 1], [0, 1]])
    np.testing.assert_array_equal(anchor_mask(phase, valid, "all"), [[1, 1], [0, 1]])
    with pytest.raises(ValueError, match="contact"):
        anchor_mask(phase, valid, "contact")


@pytest.mark.parametrize(
    "section, message",
    [
        ({"anchor_wieght": 1.0}, "unknown key finetune.anchor_wieght"),
        ({"anchor_weight": -1.0}, "finetune.anchor_weight: must be >= 0"),
        ({"anchor_weight": "big"}, "finetune.anchor_weight: expected a number"),
        ({"anchor_phases": "grasping"}, "finetune.anchor_phases: 'grasping' is not one of"),
    ],
)
def test_a_bad_finetune_section_is_named(section, message):
    with pytest.raises(InputError, match=message):
        config_from_dict({"finetune": section})


def test_the_default_is_no_anchor_and_no_extra_state():
    cfg = make_cfg()
    assert cfg.finetune.anchor_weight == 0.0 and not cfg.uses_anchor
    plain = Networks(obs_dim=3, act_dim=2, cfg=cfg.network)
    assert plain.zero_state((2,)).anchor == ()
    assert len(jax.tree.leaves(plain.zero_state((2,)))) + len(cfg.network.gru_sizes) == len(
        jax.tree.leaves(Networks(3, 2, cfg.network, anchored=True).zero_state((2,)))
    )
    with pytest.raises(ValueError, match="anchored"):
        make_losses(plain, make_cfg(finetune={"anchor_weight": 1.0}), "iil")


def test_a_training_run_refuses_an_anchor(tmp_path):
    from jaxiil.agents import program

    with pytest.raises(InputError, match="finetune.anchor_weight"):
        program.train(make_cfg(finetune={"anchor_weight": 1.0}), tmp_path / "run")
    assert not (tmp_path / "run").exists()
