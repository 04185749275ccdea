"""A second action head for the grasp phase, switched in by the actor's own phase reading.

Beyond the paper (docs/training.md, "Gating on the phase"). Given the privileged phase as an
input, the touch-graze IIP wraps 2.3 times as often as blind (docs/results.md, session 20); a
phase head on its recurrent state (jaxiil.agents.phase_reading) reads the first touch well above
a clock, yet an actor whose one MLP head acts on that state grasps no more often (session 23).
One head has to learn both of Eq. 1's behaviours, the reference's search before the touch and
the teacher's grasp after it, from one state, and every gradient of one moves the other.

With `iil.phase_gate`, the actor keeps its MLP head for the search and gains a second head of the
same shape for the grasp, acting on the same last GRU state h. The phase head's reading
p = sigmoid(w . h + b) mixes them:

    mean = (1 - p) mean_search + p mean_grasp,    log_std likewise,

so before the touch (p near 0) the search head alone acts and alone takes the gradients of
Eq. 2, and after it the grasp head takes those of Eq. 3 and the teacher term. The reading is
held out of the action's gradient (`stop_gradient` on the logit): the gate is taught by the
phase loss alone and keeps its meaning, P(first contact made | IMU history). It is blind, so
the gated actor runs on the robot: `jaxiil export` writes the gate and the grasp head into the
policy file (docs/policy_format.md, version 2), and `jaxiil.deploy.policy` runs them.

This is a mixture of two experts with a supervised gate (Jacobs et al. 1991, "Adaptive mixtures
of local experts", Neural Computation 3(1)); the supervision is the simulator's phase.

The grasp head's parameters are a flax collection of the actor's tree,
`actor_params["grasp_head"]`, with the names of the MLP head (`mlp{j}`, `mean`, `log_std`), and
start as a copy of the search head: a fresh gated actor is the same function as the ungated one
whatever the gate reads, and the two heads part only by their gradients. A tree without the
collection (every other run, the frozen reference) acts through its one head as before.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp

from jaxiil.agents import phase_reading

COLLECTION = "grasp_head"


def head_names(num_hidden: int) -> tuple[str, ...]:
    """The parameter names of an MLP head with `num_hidden` hidden layers."""
    return tuple(f"mlp{j}" for j in range(num_hidden)) + ("mean", "log_std")


def attach(actor_params: Any, num_hidden: int) -> Any:
    """The actor's parameters with a grasp head copied from its MLP head (unchanged if it has
    one). Needs the phase head (`phase_reading.attach`): the gate is its reading."""
    if COLLECTION in actor_params:
        return actor_params
    if phase_reading.COLLECTION not in actor_params:
        raise ValueError("a grasp head is gated by the phase head: attach the phase head first")
    inner = actor_params["params"]
    head = {name: jax.tree.map(jnp.copy, inner[name]) for name in head_names(num_hidden)}
    return {**actor_params, COLLECTION: head}


def gate(actor_params: Any, state: jax.Array) -> jax.Array:
    """The gate p (...,) in (0, 1) from the last GRU state (..., H): the phase head's reading,
    held out of the gradient of what the actor does with it."""
    return jax.nn.sigmoid(jax.lax.stop_gradient(phase_reading.logits(actor_params, state)))


def mix(
    p: jax.Array, search: tuple[jax.Array, jax.Array], grasp: tuple[jax.Array, jax.Array]
) -> tuple[jax.Array, jax.Array]:
    """`(1 - p) search + p grasp` for the mean and the log-std, each (..., act_dim); p (...,).
    Both heads' log-stds are already clipped to the actor's bounds, so their mix is too."""
    w = p[..., None]
    return tuple((1.0 - w) * s + w * g for s, g in zip(search, grasp, strict=True))
