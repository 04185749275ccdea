from __future__ import annotations

import chex
import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxiil.agents import distributions
from jaxiil.agents.config import NetworkConfig
from jaxiil.agents.networks import GRUCell, Networks, unroll, widen_actor_input


def _nets(gru=(8, 6), critic_gru=(5,), prev_action=False):
    cfg = NetworkConfig(
        gru_sizes=gru,
        mlp_hidden=(7,),
        critic_gru_sizes=critic_gru,
        critic_mlp_hidden=(4,),
        prev_action=prev_action,
    )
    return Networks(obs_dim=3, act_dim=2, cfg=cfg)


def _sigmoid(x):
    return 1.0 / (1.0 + np.exp(-x))


def test_gru_cell_is_flax_grucell_and_the_documented_equations():
    """Our stacked cell equals flax.linen.GRUCell given the same weights, and the equations of
    docs/policy_format.md (gate order r, z, n; b_hn inside r * (.))."""
    size, d = 8, 3
    params = GRUCell(size).init(jax.random.key(0), jnp.zeros(size), jnp.zeros(d))["params"]
    p = jax.tree.map(np.asarray, params)
    w_x, b_x, w_h, b_hn = p["w_x"], p["b_x"], p["w_h"], p["b_hn"]
    rng = np.random.default_rng(0)
    x, h = rng.normal(size=(4, d)).astype(np.float32), rng.normal(size=(4, size)).astype(np.float32)
    ours, _ = GRUCell(size).apply({"params": params}, jnp.asarray(h), jnp.asarray(x))

    gx, gh = x @ w_x + b_x, h @ w_h
    r = _sigmoid(gx[:, :size] + gh[:, :size])
    z = _sigmoid(gx[:, size : 2 * size] + gh[:, size : 2 * size])
    n = np.tanh(gx[:, 2 * size :] + r * (gh[:, 2 * size :] + b_hn))
    np.testing.assert_allclose(np.asarray(ours), (1 - z) * n + z * h, atol=1e-5)

    split = lambda w: np.split(w, 3, axis=-1)  # noqa: E731
    (ir, iz, in_), (hr, hz, hn), (bir, biz, bin_) = split(w_x), split(w_h), split(b_x)
    flax_params = {
        "ir": {"kernel": ir, "bias": bir},
        "iz": {"kernel": iz, "bias": biz},
        "in": {"kernel": in_, "bias": bin_},
        "hr": {"kernel": hr},
        "hz": {"kernel": hz},
        "hn": {"kernel": hn, "bias": b_hn},
    }
    theirs, _ = nn.GRUCell(size).apply({"params": flax_params}, jnp.asarray(h), jnp.asarray(x))
    np.testing.assert_allclose(np.asarray(ours), np.asarray(theirs), atol=1e-5)
    # the recurrent blocks are initialised orthogonal per gate, as flax does
    for block in split(w_h):
        np.testing.assert_allclose(block.T @ block, np.eye(size), atol=1e-4)


def test_unroll_reset_equals_separate_episodes():
    nets = _nets()
    params = nets.init_actor(jax.random.key(1))
    xs = jax.random.normal(jax.random.key(2), (10, 1, 3))
    resets = jnp.zeros((10, 1), bool).at[0].set(True).at[6].set(True)
    step = lambda c, x: nets.actor_step(params, c, x)  # noqa: E731
    junk = tuple(jnp.full((1, h), 3.0) for h in (8, 6))  # a reset must discard any carry
    _, _, (mean, _) = unroll(step, junk, xs, resets)
    zero = nets.zero_state((1,)).actor
    _, _, (m1, _) = unroll(step, zero, xs[:6], jnp.zeros((6, 1), bool))
    _, _, (m2, _) = unroll(step, zero, xs[6:], jnp.zeros((4, 1), bool))
    np.testing.assert_allclose(mean, jnp.concatenate([m1, m2]), atol=1e-6)
    # and without the reset the second episode would see the first one's memory
    _, _, (m_no, _) = unroll(step, zero, xs, jnp.zeros((10, 1), bool))
    assert not np.allclose(m_no[6:], m2, atol=1e-4)


def test_twin_critics_are_independent_and_batched():
    nets = _nets(prev_action=True)
    params = nets.init_critics(jax.random.key(3))
    state = nets.zero_state((5,))
    chex.assert_shape(state.critic[0], (5, 2, 5))
    x = nets.policy_input(jnp.ones((5, 3)), jnp.ones((5, 2)))
    chex.assert_shape(x, (5, 5))
    carry, feat = nets.critic_encode(params, state.critic, x)
    chex.assert_shape(feat, (5, 2, 5))
    q = nets.critic_q(params, feat, jnp.zeros((5, 2)))
    chex.assert_shape(q, (5, 2))
    assert not np.allclose(q[:, 0], q[:, 1])  # two differently initialised critics


def test_feedforward_networks_have_empty_carries():
    nets = _nets(gru=(), critic_gru=())
    actor = nets.init_actor(jax.random.key(4))
    critic = nets.init_critics(jax.random.key(5))
    state = nets.zero_state((2,))
    assert state.actor == () and state.critic == ()
    carry, (mean, log_std) = nets.actor_step(actor, state.actor, jnp.ones((2, 3)))
    assert carry == () and mean.shape == (2, 2)
    _, feat = nets.critic_encode(critic, (), jnp.ones((2, 3)))
    assert nets.critic_q(critic, feat, mean).shape == (2, 2)


def test_tanh_gaussian_log_prob_matches_sample_and_stays_finite():
    mean = jnp.array([[0.3, -1.0], [8.0, -9.0]])
    log_std = jnp.array([[-0.5, 0.2], [-1.0, -2.0]])
    a, logp = distributions.sample(jax.random.key(6), mean, log_std)
    assert np.all(np.isfinite(logp))
    np.testing.assert_allclose(
        distributions.log_prob(a[:1], mean[:1], log_std[:1]), logp[:1], rtol=1e-4
    )
    g = jax.grad(lambda m: distributions.sample(jax.random.key(7), m, log_std)[1].sum())(mean)
    assert np.all(np.isfinite(g))  # saturated tanh must not give NaN gradients
    # the density integrates to one over (-1, 1) (1-D check on a grid)
    grid = jnp.linspace(-1 + 1e-5, 1 - 1e-5, 200001)[:, None]
    dens = jnp.exp(distributions.log_prob(grid, jnp.array([0.4]), jnp.array([-0.3])))
    assert abs(float(jnp.trapezoid(dens, grid[:, 0])) - 1.0) < 1e-3


@pytest.mark.parametrize("gru, mlp", [((8, 6), (7,)), ((), (7,)), ((), ())])
def test_a_widened_actor_ignores_the_new_input_and_keeps_its_actions(gru, mlp):
    """Zero weights on an input inserted at the observation's end (before the previous action,
    where `sensors.phase_oracle` puts the phase): over 6 steps the widened actor's means, log
    stds and carries equal the original's along the same inputs, whatever the new one holds."""
    cfg = NetworkConfig(gru_sizes=gru, mlp_hidden=mlp, prev_action=True)
    narrow, wide = Networks(obs_dim=3, act_dim=2, cfg=cfg), Networks(obs_dim=4, act_dim=2, cfg=cfg)
    params = narrow.init_actor(jax.random.key(1))
    widened = widen_actor_input(params, at=3)
    chex.assert_trees_all_equal_structs(widened, wide.init_actor(jax.random.key(2)))
    chex.assert_trees_all_equal_shapes(widened, wide.init_actor(jax.random.key(2)))
    rng = np.random.default_rng(3)
    xs = jnp.asarray(rng.normal(size=(6, 5, narrow.input_dim)), jnp.float32)
    phase = jnp.asarray(rng.normal(scale=5.0, size=(6, 5, 1)), jnp.float32)
    xs_wide = jnp.concatenate([xs[..., :3], phase, xs[..., 3:]], axis=-1)
    resets = jnp.zeros((6, 5), bool)
    carry0 = narrow.zero_state((5,)).actor
    out = unroll(lambda c, x: narrow.actor_step(params, c, x), carry0, xs, resets)
    out_wide = unroll(lambda c, x: wide.actor_step(widened, c, x), carry0, xs_wide, resets)
    chex.assert_trees_all_close(out, out_wide, atol=1e-6)
    # and the new input is not read: moving it changes nothing, while moving an old one does
    other = xs_wide.at[..., 3].add(1.0)
    chex.assert_trees_all_close(
        unroll(lambda c, x: wide.actor_step(widened, c, x), carry0, other, resets), out_wide
    )
    step = lambda c, x: wide.actor_step(widened, c, x)  # noqa: E731
    _, _, (mean_moved, _) = unroll(step, carry0, xs_wide.at[..., 0].add(1.0), resets)
    assert float(jnp.abs(mean_moved - out_wide[2][0]).max()) > 1e-4
    with pytest.raises(ValueError, match="outside"):
        widen_actor_input(params, at=narrow.input_dim + 1)
