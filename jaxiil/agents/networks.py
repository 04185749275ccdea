"""The recurrent actor (the IIP) and the twin recurrent critics.

Actor (paper, "Interaction inferential policy"): a stack of GRU layers `h_k = f(x_k, h_{k-1})`
(`GRUCell`: flax.linen.GRUCell's cell with stacked gates, the cell of docs/policy_format.md,
gate order r, z, n; tests/agents/test_networks.py checks it against flax's), then an MLP head on
the last layer's state giving the mean and log-std of a tanh-squashed Gaussian. With no GRU
layers the actor is a plain MLP on the current input (the feedforward baseline).

Critics: two independent networks, each with its own recurrent encoder of the input history and
an MLP head on `concat(encoding, action)`. Their parameters are stacked on a leading axis of 2
and applied with `jax.vmap`; their carries keep the twin axis second to last, `(..., 2, H)`, so
that every stored recurrent state has the batch (or buffer) axis first.

All step functions handle one control step for any leading batch shape; `unroll` runs a step
function along time with the episode-boundary reset `h = where(reset, 0, h)`.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import flax.linen as nn
import jax
import jax.numpy as jnp
from flax import struct

from jaxiil.agents import distributions, phase_gate
from jaxiil.agents.config import NetworkConfig

Carry = tuple[jax.Array, ...]  # one (..., H_l) array per GRU layer; () for an MLP

_ACTIVATIONS: dict[str, Callable[[jax.Array], jax.Array]] = {
    "relu": nn.relu,
    "tanh": jnp.tanh,
    "elu": nn.elu,
    "gelu": nn.gelu,
}


def _stacked_orthogonal(key, shape, dtype=jnp.float32):
    """(H, 3H): one orthogonal (H, H) block per gate, as flax's GRUCell initialises hr, hz, hn."""
    h = shape[0]
    keys = jax.random.split(key, 3)
    return jnp.concatenate([nn.initializers.orthogonal()(k, (h, h), dtype) for k in keys], axis=1)


class GRUCell(nn.Module):
    """The cell of flax.linen.GRUCell with its gate weights stacked in the order r, z, n.

    Parameters are exactly the arrays of docs/policy_format.md: `w_x` (D, 3H), `b_x` (3H,),
    `w_h` (H, 3H), `b_hn` (H,). Stacking makes a step two matmuls instead of flax's six small
    ones, which is what a CPU spends its time on in a recurrent update (benchmarks/).

        r = sigmoid(gx_r + gh_r); z = sigmoid(gx_z + gh_z); n = tanh(gx_n + r * (gh_n + b_hn))
        h' = (1 - z) * n + z * h,      gx = x w_x + b_x,  gh = h w_h
    """

    features: int

    @nn.compact
    def __call__(self, h: jax.Array, x: jax.Array) -> tuple[jax.Array, jax.Array]:
        size = self.features
        w_x = self.param("w_x", nn.initializers.lecun_normal(), (x.shape[-1], 3 * size))
        b_x = self.param("b_x", nn.initializers.zeros_init(), (3 * size,))
        w_h = self.param("w_h", _stacked_orthogonal, (size, 3 * size))
        b_hn = self.param("b_hn", nn.initializers.zeros_init(), (size,))
        gx = x @ w_x + b_x
        gh = h @ w_h
        r = jax.nn.sigmoid(gx[..., :size] + gh[..., :size])
        z = jax.nn.sigmoid(gx[..., size : 2 * size] + gh[..., size : 2 * size])
        n = jnp.tanh(gx[..., 2 * size :] + r * (gh[..., 2 * size :] + b_hn))
        h = (1.0 - z) * n + z * h
        return h, h


class Actor(nn.Module):
    """One control step of the actor: `(carry, x) -> (carry', (mean, log_std))`.

    Parameter names follow docs/policy_format.md: `gru{l}`, `mlp{j}`, `mean`, `log_std`.
    """

    gru_sizes: Sequence[int]
    mlp_hidden: Sequence[int]
    act_dim: int
    activation: str = "relu"
    log_std_min: float = -5.0
    log_std_max: float = 2.0

    @nn.compact
    def __call__(self, carry: Carry, x: jax.Array) -> tuple[Carry, tuple[jax.Array, jax.Array]]:
        new_carry = []
        for layer, size in enumerate(self.gru_sizes):
            h, x = GRUCell(size, name=f"gru{layer}")(carry[layer], x)
            new_carry.append(h)
        act = _ACTIVATIONS[self.activation]
        for j, size in enumerate(self.mlp_hidden):
            x = act(nn.Dense(size, name=f"mlp{j}")(x))
        mean = nn.Dense(self.act_dim, name="mean")(x)
        log_std = nn.Dense(self.act_dim, name="log_std")(x)
        log_std = distributions.clip_log_std(log_std, self.log_std_min, self.log_std_max)
        return tuple(new_carry), (mean, log_std)


class Critic(nn.Module):
    """One critic: a recurrent encoder (`encode`) and a Q head on (encoding, action) (`q`),
    or on (encoding, privileged features, action) for an asymmetric critic
    (`network.critic_privileged`, jaxiil.arm.privileged)."""

    gru_sizes: Sequence[int]
    mlp_hidden: Sequence[int]
    activation: str = "relu"

    def setup(self) -> None:
        self.cells = [GRUCell(size) for size in self.gru_sizes]
        self.layers = [nn.Dense(size) for size in self.mlp_hidden]
        self.out = nn.Dense(1)

    def encode(self, carry: Carry, x: jax.Array) -> tuple[Carry, jax.Array]:
        new_carry = []
        for cell, h in zip(self.cells, carry, strict=True):
            h, x = cell(h, x)
            new_carry.append(h)
        return tuple(new_carry), x

    def q(self, feature: jax.Array, action: jax.Array, privileged=None) -> jax.Array:
        parts = [feature, action] if privileged is None else [feature, privileged, action]
        x = jnp.concatenate(parts, axis=-1)
        act = _ACTIVATIONS[self.activation]
        for layer in self.layers:
            x = act(layer(x))
        return self.out(x)[..., 0]

    def __call__(self, carry: Carry, x: jax.Array, action: jax.Array, privileged=None):
        _, feature = self.encode(carry, x)
        return self.q(feature, action, privileged)


@struct.dataclass
class RecurrentState:
    """The recurrent states needed to continue (or start a stored window of) an episode.

    Attributes:
        actor: actor carry, one (..., H_l) array per layer.
        critic: online-critic carry, one (..., 2, H_l) array per layer (twin axis second to last).
        reference: carry of the frozen exploration reference policy, like `actor`.
        prev_action: (..., act_dim) the action of the previous step (zero at an episode start).
        anchor: carry of the frozen starting actor of an anchored fine-tuning
            (`finetune.anchor_weight`), like `actor`; () without an anchor (`Networks.anchored`
            false), so that every other run's states, buffers and checkpoints keep their leaves.
    """

    actor: Carry
    critic: Carry
    reference: Carry
    prev_action: jax.Array
    anchor: Carry = ()


@dataclass(frozen=True)
class Networks:
    """The static description of the networks: modules, sizes and input layout.

    `privileged_dim` > 0: the critics' Q heads also take that many privileged features of the
    true state (the env's info["privileged"]); the actor never does. `anchored`: the recurrent
    states also hold the carry of a fine-tuning's frozen anchor actor (`RecurrentState.anchor`).
    """

    obs_dim: int
    act_dim: int
    cfg: NetworkConfig
    privileged_dim: int = 0
    anchored: bool = False

    @property
    def actor(self) -> Actor:
        c = self.cfg
        return Actor(
            c.gru_sizes, c.mlp_hidden, self.act_dim, c.activation, c.log_std_min, c.log_std_max
        )

    @property
    def critic(self) -> Critic:
        return Critic(self.cfg.critic_gru_sizes, self.cfg.critic_mlp_hidden, self.cfg.activation)

    @property
    def input_dim(self) -> int:
        return self.obs_dim + (self.act_dim if self.cfg.prev_action else 0)

    def policy_input(self, obs: jax.Array, prev_action: jax.Array) -> jax.Array:
        """The network input (..., input_dim): obs, plus the previous action if configured."""
        if self.cfg.prev_action:
            return jnp.concatenate([obs, prev_action], axis=-1)
        return obs

    def zero_state(self, batch_shape: tuple[int, ...] = ()) -> RecurrentState:
        """All-zero recurrent state (the state at the start of every episode)."""
        zeros = lambda *s: jnp.zeros(batch_shape + s, jnp.float32)  # noqa: E731
        return RecurrentState(
            actor=tuple(zeros(h) for h in self.cfg.gru_sizes),
            critic=tuple(zeros(2, h) for h in self.cfg.critic_gru_sizes),
            reference=tuple(zeros(h) for h in self.cfg.gru_sizes),
            prev_action=zeros(self.act_dim),
            anchor=tuple(zeros(h) for h in self.cfg.gru_sizes) if self.anchored else (),
        )

    def init_actor(self, key: jax.Array) -> Any:
        carry = self.zero_state().actor
        return self.actor.init(key, carry, jnp.zeros((self.input_dim,)))

    def init_critics(self, key: jax.Array) -> Any:
        """Twin critic parameters stacked on a leading axis of 2."""
        carry = tuple(jnp.zeros((h,)) for h in self.cfg.critic_gru_sizes)
        x, a = jnp.zeros((self.input_dim,)), jnp.zeros((self.act_dim,))
        p = jnp.zeros((self.privileged_dim,)) if self.privileged_dim else None
        return jax.vmap(lambda k: self.critic.init(k, carry, x, a, p))(jax.random.split(key, 2))

    # one control step -------------------------------------------------------------------------

    @property
    def grasp_head(self) -> Actor:
        """The gated actor's second MLP head (`iil.phase_gate`, jaxiil.agents.phase_gate): an
        Actor without GRU layers, so with the MLP head's names, acting on the last GRU state."""
        c = self.cfg
        return Actor((), c.mlp_hidden, self.act_dim, c.activation, c.log_std_min, c.log_std_max)

    def actor_step(self, params: Any, carry: Carry, x: jax.Array):
        """(carry, x (..., input_dim)) -> (carry', (mean, log_std) each (..., act_dim)).

        Parameters with a grasp head (`iil.phase_gate`) act through both heads, mixed by the
        phase head's reading of the new last GRU state (jaxiil.agents.phase_gate)."""
        carry, out = self.actor.apply(params, carry, x)
        if phase_gate.COLLECTION in params:
            h = carry[-1]
            _, grasp = self.grasp_head.apply({"params": params[phase_gate.COLLECTION]}, (), h)
            out = phase_gate.mix(phase_gate.gate(params, h), out, grasp)
        return carry, out

    def critic_encode(self, params: Any, carry: Carry, x: jax.Array) -> tuple[Carry, jax.Array]:
        """Both critic encoders: carry (..., 2, H), x (..., input_dim) -> carry', (..., 2, F)."""

        def one(p, c):
            return self.critic.apply(p, c, x, method=Critic.encode)

        twin_first = tuple(jnp.moveaxis(h, -2, 0) for h in carry)
        new, feature = jax.vmap(one)(params, twin_first)
        if not self.cfg.critic_gru_sizes:  # feedforward critic: the feature is the input
            feature = jnp.broadcast_to(x, (2,) + x.shape)
        return tuple(jnp.moveaxis(h, 0, -2) for h in new), jnp.moveaxis(feature, 0, -2)

    def critic_q(
        self, params: Any, feature: jax.Array, action: jax.Array, privileged=None
    ) -> jax.Array:
        """Both Q heads: feature (..., 2, F), action (..., act_dim), privileged (..., P) when
        `privileged_dim` > 0 (else None) -> q (..., 2)."""
        if (privileged is None) != (self.privileged_dim == 0):
            raise ValueError(
                f"critic_q: the critics take {self.privileged_dim} privileged features, "
                f"got {None if privileged is None else privileged.shape}"
            )

        def one(p, f):
            return self.critic.apply(p, f, action, privileged, method=Critic.q)

        q = jax.vmap(one)(params, jnp.moveaxis(feature, -2, 0))
        return jnp.moveaxis(q, 0, -1)


def reset_carry(carry: Carry, reset: jax.Array) -> Carry:
    """`where(reset, 0, h)` for every layer; reset (...,) broadcasts over trailing axes."""

    def one(h):
        r = reset.reshape(reset.shape + (1,) * (h.ndim - reset.ndim))
        return jnp.where(r, jnp.zeros_like(h), h)

    return tuple(one(h) for h in carry)


def unroll(step: Callable, carry: Carry, xs: jax.Array, resets: jax.Array):
    """Run `step(carry, x) -> (carry', y)` along time with episode resets.

    Args:
        step: one-step function of the network (parameters already bound).
        carry: the carry entering the first step, leaves (B, ...).
        xs: (T, B, input_dim) inputs, time-major.
        resets: (T, B) bool, true where x_t is the first input of an episode (carry zeroed first).

    Returns:
        final carry, per-step post-step carries (leaves (T, B, ...)), per-step outputs (T, ...).
    """

    def body(c, inp):
        x, r = inp
        c = reset_carry(c, r)
        c, y = step(c, x)
        return c, (c, y)

    final, (carries, ys) = jax.lax.scan(body, carry, (xs, resets))
    return final, carries, ys


def widen_actor_input(params: Any, at: int) -> Any:
    """Actor parameters that take one more input component, inserted at index `at`, with zero
    weights on it: the same function of the old inputs, blind to the new one.

    Why: a reference trained on the 36 IMU numbers is the frozen Eq. 2 target of an iil stage
    whose env appends the privileged phase (`sensors.phase_oracle`, a diagnostic). Widened, it
    keeps its own actions on every step whatever the phase, so the reference is the same policy
    in the oracle run as in its blind control, and only the IIP reads the phase.

    The layers that read the input are the first GRU's `w_x` (D, 3H); with no GRU the first
    MLP layer's kernel (D, H); with neither, the `mean` and `log_std` kernels (D, act_dim).
    """
    inner = dict(params["params"])
    if "gru0" in inner:
        targets = [("gru0", "w_x")]
    elif "mlp0" in inner:
        targets = [("mlp0", "kernel")]
    else:
        targets = [("mean", "kernel"), ("log_std", "kernel")]
    for layer, name in targets:
        w = inner[layer][name]
        if not 0 <= at <= w.shape[0]:
            raise ValueError(f"input index {at} outside the layer's {w.shape[0]} inputs")
        zeros = jnp.zeros((1,) + w.shape[1:], w.dtype)
        inner[layer] = {**inner[layer], name: jnp.concatenate([w[:at], zeros, w[at:]], axis=0)}
    return {**params, "params": inner}
