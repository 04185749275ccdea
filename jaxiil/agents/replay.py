"""The sequence replay buffer: a ring buffer of fixed-length sequences on the device.

Each iteration every environment contributes one sequence of `burn_in + steps_per_iter`
transitions: the last `burn_in` transitions of its previous sequence followed by its new ones,
together with the recurrent state that entered the first of them (R2D2, Kapturowski et al. 2019:
stored state plus burn-in). Consecutive sequences of one env thus overlap by exactly the burn-in,
so every transition lies once in a trained (non-burn-in) region.

The buffer is a pytree: every leaf has the capacity as its leading axis; `add` and `sample` are
pure functions that jit and vmap.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
from flax import struct


@struct.dataclass
class Transition:
    """One control step (leading axes: whatever batch / time axes the caller has).

    Attributes:
        obs: (obs_dim,) the observation the action was chosen on.
        next_obs: (obs_dim,) the next observation of the same episode (info["terminal_obs"]).
        action: (act_dim,) the action taken, in [-1, 1].
        reward_exploration, reward_grasp: () the two rewards (docs/env_contract.md).
        terminated: () float, 1 where the episode ended without bootstrapping.
        done: () float, 1 where the episode ended (terminated or truncated).
        reset: () bool, true where `obs` is the first observation of an episode.
        phase: () int32, 0 before the first contact, 1 from it on (privileged).
        valid: () float, 0 for the padding that fills the burn-in before an env's first data.
        guided: () float, 1 where a grasp guide (jaxiil.agents.guide) chose the action.
        teacher_action: (act_dim,) the guide's teacher's action for this step, in every env.
        teacher_active: () float, 1 where the teacher had an action (after the contact).
        privileged, next_privileged: (P,) the critics' privileged features of the true state
            before and after the step (info["privileged"], info["next_privileged"]).
      The guide's three are None without a guide, the privileged two unless
      `network.critic_privileged` (no leaves: the buffer of a run without them keeps its old
      layout).
    """

    obs: jax.Array
    next_obs: jax.Array
    action: jax.Array
    reward_exploration: jax.Array
    reward_grasp: jax.Array
    terminated: jax.Array
    done: jax.Array
    reset: jax.Array
    phase: jax.Array
    valid: jax.Array
    guided: jax.Array | None = None
    teacher_action: jax.Array | None = None
    teacher_active: jax.Array | None = None
    privileged: jax.Array | None = None
    next_privileged: jax.Array | None = None


def empty_transitions(
    shape: tuple[int, ...],
    obs_dim: int,
    act_dim: int,
    guided: bool = False,
    privileged_dim: int = 0,
) -> Transition:
    """Padding transitions of a given leading shape: invalid, each an episode start (with a
    guide's leaves where the run has a grasp guide, privileged features where its critics
    take them)."""
    f = lambda *s: jnp.zeros(shape + s, jnp.float32)  # noqa: E731
    return Transition(
        obs=f(obs_dim),
        next_obs=f(obs_dim),
        action=f(act_dim),
        reward_exploration=f(),
        reward_grasp=f(),
        terminated=f(),
        done=f(),
        reset=jnp.ones(shape, bool),
        phase=jnp.zeros(shape, jnp.int32),
        valid=f(),
        guided=f() if guided else None,
        teacher_action=f(act_dim) if guided else None,
        teacher_active=f() if guided else None,
        privileged=f(privileged_dim) if privileged_dim else None,
        next_privileged=f(privileged_dim) if privileged_dim else None,
    )


@struct.dataclass
class SequenceBuffer:
    """Ring buffer of sequences.

    Attributes:
        data: Transition with leaves (capacity, seq_len, ...).
        start_state: the recurrent state entering each sequence, leaves (capacity, ...).
        insert_pos: () int32, where the next sequence is written.
        size: () int32, number of filled slots (<= capacity).
    """

    data: Transition
    start_state: Any
    insert_pos: jax.Array
    size: jax.Array

    @property
    def capacity(self) -> int:
        return self.data.valid.shape[0]


def init(example_sequence: Transition, example_state: Any, capacity: int) -> SequenceBuffer:
    """An empty buffer shaped after one sequence (leaves (seq_len, ...)) and one state."""
    alloc = lambda x: jnp.zeros((capacity,) + x.shape, x.dtype)  # noqa: E731
    return SequenceBuffer(
        data=jax.tree.map(alloc, example_sequence),
        start_state=jax.tree.map(alloc, example_state),
        insert_pos=jnp.zeros((), jnp.int32),
        size=jnp.zeros((), jnp.int32),
    )


def add(buffer: SequenceBuffer, sequences: Transition, states: Any) -> SequenceBuffer:
    """Write N sequences (leaves (N, seq_len, ...)) and their start states (leaves (N, ...)).

    The oldest sequences are overwritten once the buffer is full (N <= capacity).
    """
    n = sequences.valid.shape[0]
    cap = buffer.capacity
    if n > cap:
        raise ValueError(f"cannot add {n} sequences to a buffer of capacity {cap}")
    idx = (buffer.insert_pos + jnp.arange(n)) % cap
    put = lambda store, new: store.at[idx].set(new)  # noqa: E731
    return SequenceBuffer(
        data=jax.tree.map(put, buffer.data, sequences),
        start_state=jax.tree.map(put, buffer.start_state, states),
        insert_pos=(buffer.insert_pos + n) % cap,
        size=jnp.minimum(buffer.size + n, cap),
    )


def sample(buffer: SequenceBuffer, key: jax.Array, batch_size: int) -> tuple[Transition, Any]:
    """Draw `batch_size` sequences uniformly (with replacement) from the filled slots.

    Returns:
        sequences with leaves (batch_size, seq_len, ...) and their start states (batch_size, ...).
    """
    idx = jax.random.randint(key, (batch_size,), 0, jnp.maximum(buffer.size, 1))
    take = lambda x: x[idx]  # noqa: E731
    return jax.tree.map(take, buffer.data), jax.tree.map(take, buffer.start_state)
