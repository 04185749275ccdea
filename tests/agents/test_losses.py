from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import optax

from jaxiil.agents import distributions, replay
from jaxiil.agents.losses import make_batch, make_losses, masked_mean, unroll_window
from jaxiil.agents.networks import Networks, unroll


def _random_batch(nets, cfg, key, b=6, reset_first=False):
    """Random sequences (leaves (B, L, ...)) with an episode boundary in the middle (and at the
    start with `reset_first`); random stored start states."""
    length = cfg.seq_len
    ks = jax.random.split(key, 6)
    seq = replay.empty_transitions((b, length), nets.obs_dim, nets.act_dim)
    reset = jnp.zeros((b, length), bool).at[:, length // 2].set(True).at[:, 0].set(reset_first)
    seq = seq.replace(
        obs=jax.random.normal(ks[0], (b, length, nets.obs_dim)),
        next_obs=jax.random.normal(ks[1], (b, length, nets.obs_dim)),
        action=jax.random.uniform(ks[2], (b, length, nets.act_dim), minval=-1, maxval=1),
        reward_grasp=jax.random.normal(ks[3], (b, length)),
        phase=jax.random.bernoulli(ks[4], 0.5, (b, length)).astype(jnp.int32),
        reset=reset,
        valid=jnp.ones((b, length)),
    )
    start = nets.zero_state((b,))
    start = jax.tree.map(lambda x: jax.random.normal(ks[5], x.shape), start)
    return make_batch(nets, cfg, "iil", seq, start)


def _setup(tiny_cfg, **over):
    cfg = tiny_cfg(**over)
    nets = Networks(obs_dim=3, act_dim=2, cfg=cfg.network)
    actor = nets.init_actor(jax.random.key(0))
    critic = nets.init_critics(jax.random.key(1))
    return cfg, nets, actor, critic


def test_masked_mean_is_guarded_and_weights_only_masked_errors():
    err = jnp.array([1.0, 100.0, 3.0])
    assert float(masked_mean(err, jnp.array([1.0, 0.0, 1.0]))) == 2.0
    assert float(masked_mean(err, jnp.zeros(3))) == 0.0
    g = jax.grad(lambda e: masked_mean(e, jnp.zeros(3)))(err)
    assert np.all(np.isfinite(g)) and float(jnp.abs(g).sum()) == 0.0


def test_losses_are_finite_with_finite_gradients(tiny_cfg):
    cfg, nets, actor, critic = _setup(tiny_cfg)
    batch = _random_batch(nets, cfg, jax.random.key(2))
    prepare, critic_loss, actor_loss, alpha_loss = make_losses(nets, cfg, "iil")
    log_alpha = jnp.log(0.1)

    @jax.jit  # one compile instead of op-by-op dispatch of every scan and its gradient
    def all_grads(actor, critic, log_alpha, batch):
        pre = prepare(actor, critic, critic, actor, batch)
        (lc, _), gc = jax.value_and_grad(critic_loss, has_aux=True)(
            critic, critic, pre, log_alpha, batch, jax.random.key(3)
        )
        masks = (batch.valid * (batch.phase == 0), batch.valid * (batch.phase == 1))
        (la, (metrics, logp)), ga = jax.value_and_grad(actor_loss, has_aux=True)(
            actor, critic, pre, log_alpha, batch, masks, jax.random.key(4)
        )
        (lt, _), gt = jax.value_and_grad(alpha_loss, has_aux=True)(log_alpha, logp, masks[1])
        return (lc, la, lt, gt), (gc, ga), metrics

    values, grads, metrics = all_grads(actor, critic, log_alpha, batch)
    for value in values:
        assert np.isfinite(float(value))
    for tree in grads:
        leaves = jax.tree.leaves(tree)
        assert all(np.all(np.isfinite(x)) for x in leaves)
        assert sum(float(jnp.abs(x).sum()) for x in leaves) > 0
    # the reference is the actor itself here: the exploration loss is (numerically) zero
    assert abs(float(metrics["actor_exploration_loss"])) < 1e-10


def test_burn_in_carries_no_gradient(tiny_cfg):
    """Through the real losses: d loss / d input is zero on the burn-in steps, not after."""
    cfg, nets, actor, critic = _setup(tiny_cfg)
    batch = _random_batch(nets, cfg, jax.random.key(5))
    burn = cfg.replay.burn_in
    prepare, critic_loss, actor_loss, _ = make_losses(nets, cfg, "iil")
    masks = (batch.valid * 0.5, batch.valid * 0.5)

    def losses(xs):
        b = batch.replace(xs=xs)
        pre = prepare(actor, critic, critic, actor, b)
        lc, _ = critic_loss(critic, critic, pre, jnp.log(0.1), b, jax.random.key(3))
        la, _ = actor_loss(actor, critic, pre, jnp.log(0.1), b, masks, jax.random.key(4))
        return lc + la

    g = jax.jit(jax.grad(losses))(batch.xs)
    assert float(jnp.abs(g[:burn]).max()) == 0.0  # stop_gradient on the burn-in
    assert float(jnp.abs(g[burn:]).max()) > 0.0
    # but the burn-in does change the trained steps' values (the state is warmed up)
    _, (m1, _) = unroll_window(nets.actor_step, actor, batch.start.actor, batch, burn)
    _, (m2, _) = unroll_window(
        nets.actor_step,
        actor,
        batch.start.actor,
        batch.replace(xs=batch.xs.at[:burn].add(1.0)),
        burn,
    )
    assert not np.allclose(m1, m2)
    # and the fused no-gradient pass enters the trained steps with the same state
    pre = prepare(actor, critic, critic, actor, batch)
    _, _, (m3, _) = unroll(
        lambda c, x: nets.actor_step(actor, c, x),
        pre.actor_in,
        batch.xs[burn:],
        batch.resets[burn:],
    )
    np.testing.assert_allclose(m1, m3, atol=1e-5)


def test_critic_target_ignores_bootstrap_after_termination(tiny_cfg):
    cfg, nets, actor, critic = _setup(tiny_cfg, sac={"gamma": 0.5})
    batch = _random_batch(nets, cfg, jax.random.key(6))
    prepare, critic_loss, _, _ = make_losses(nets, cfg, "iil")

    @jax.jit
    def metrics(batch):
        pre = prepare(actor, critic, critic, actor, batch)
        return critic_loss(critic, critic, pre, jnp.log(0.1), batch, jax.random.key(7))[1]

    m = metrics(batch.replace(terminated=jnp.ones_like(batch.terminated)))
    np.testing.assert_allclose(float(m["target_q"]), float(batch.rewards.mean()), rtol=1e-5)
    m2 = metrics(batch)
    assert abs(float(m2["target_q"]) - float(batch.rewards.mean())) > 1e-4


def test_exploration_loss_alone_makes_the_iip_reproduce_the_reference(tiny_cfg):
    """Eq. 2 only (all transitions assigned to it, grasp weight 0): the IIP's deterministic
    actions converge to the frozen reference's along the same observations, and generalise to
    unseen observation sequences."""
    cfg, nets, _, critic = _setup(tiny_cfg, iil={"grasp_weight": 0.0})
    reference = nets.init_actor(jax.random.key(10))
    # a reference with large, history-dependent actions, so that matching it is not trivial
    reference = jax.tree_util.tree_map_with_path(
        lambda p, x: 4.0 * x if "mean" in jax.tree_util.keystr(p) else x, reference
    )
    iip = nets.init_actor(jax.random.key(11))
    prepare, _, actor_loss, _ = make_losses(nets, cfg, "iil")
    tx = optax.adam(1e-2)

    def mse(params, batch):
        burn = cfg.replay.burn_in
        _, (m, _) = unroll_window(nets.actor_step, params, batch.start.actor, batch, burn)
        _, (r, _) = unroll_window(nets.actor_step, reference, batch.start.reference, batch, burn)
        return jnp.mean((distributions.mode(m) - distributions.mode(r)) ** 2)

    @jax.jit
    def train(params, key):
        def step(carry, k):
            params, opt = carry
            k_batch, k_loss = jax.random.split(k)
            batch = _random_batch(nets, cfg, k_batch, b=16, reset_first=True)
            ones = batch.valid
            pre = prepare(params, critic, critic, reference, batch)
            grads, _ = jax.grad(actor_loss, has_aux=True)(
                params, critic, pre, jnp.log(0.1), batch, (ones, 0 * ones), k_loss
            )
            upd, opt = tx.update(grads, opt, params)
            return (optax.apply_updates(params, upd), opt), None

        (params, _), _ = jax.lax.scan(step, (params, tx.init(params)), jax.random.split(key, 1000))
        return params

    # windows that start an episode: the two policies' stored start states would otherwise
    # differ (random here), an error no imitation can remove
    held_out = _random_batch(nets, cfg, jax.random.key(99), b=64, reset_first=True)
    before = float(mse(iip, held_out))
    after = float(mse(train(iip, jax.random.key(12)), held_out))
    print(f"Eq. 2 alone: held-out action MSE {before:.4f} -> {after:.5f}")
    assert before > 0.05, before
    assert after < 0.05 * before, (before, after)
