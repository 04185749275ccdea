"""The tanh-squashed diagonal Gaussian of the actor (SAC, Haarnoja et al. 2018, appendix C).

An action is `a = tanh(u)` with `u ~ N(mean, exp(log_std)^2)`; its log-density is the Gaussian
one minus the log-Jacobian of tanh, `sum log(1 - tanh(u)^2)`.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

_LOG_2PI = jnp.log(2.0 * jnp.pi)


def _log_one_minus_tanh_sq(u: jax.Array) -> jax.Array:
    # log(1 - tanh(u)^2) = 2 (log 2 - u - softplus(-2u)): finite for large |u|, where the naive
    # form underflows to log(0) and gives -inf log-probs and NaN gradients
    return 2.0 * (jnp.log(2.0) - u - jax.nn.softplus(-2.0 * u))


def clip_log_std(log_std: jax.Array, low: float, high: float) -> jax.Array:
    """Bound log_std softly into [low, high] (tanh rescaling keeps a gradient at the edges)."""
    return low + 0.5 * (high - low) * (jnp.tanh(log_std) + 1.0)


def sample(key: jax.Array, mean: jax.Array, log_std: jax.Array) -> tuple[jax.Array, jax.Array]:
    """A reparameterised sample and its log-probability.

    Args:
        key: PRNG key.
        mean, log_std: (..., act_dim) pre-squash Gaussian parameters.

    Returns:
        action (..., act_dim) in (-1, 1) and log_prob (...,).
    """
    std = jnp.exp(log_std)
    eps = jax.random.normal(key, mean.shape, mean.dtype)
    u = mean + std * eps
    gauss = -0.5 * (eps**2 + _LOG_2PI) - log_std
    log_prob = jnp.sum(gauss - _log_one_minus_tanh_sq(u), axis=-1)
    return jnp.tanh(u), log_prob


def log_prob(action: jax.Array, mean: jax.Array, log_std: jax.Array) -> jax.Array:
    """Log-probability (...,) of squashed actions (..., act_dim) strictly inside (-1, 1)."""
    a = jnp.clip(action, -1.0 + 1e-6, 1.0 - 1e-6)
    u = jnp.arctanh(a)
    z = (u - mean) * jnp.exp(-log_std)
    gauss = -0.5 * (z**2 + _LOG_2PI) - log_std
    return jnp.sum(gauss - _log_one_minus_tanh_sq(u), axis=-1)


def mode(mean: jax.Array) -> jax.Array:
    """The deterministic action `tanh(mean)` (the deployed action, docs/policy_format.md)."""
    return jnp.tanh(mean)
