"""An auxiliary loss that teaches the actor's memory to read the interaction phase.

Beyond the paper (docs/training.md, "Reading the phase"). The blind actor's main loss on the
touch-graze task is that it cannot tell when its first touch happened (docs/results.md,
sessions 14 and 20): given the privileged phase as an input it wraps 2.3 times as often, but no
robot has that input. The phase is still known in simulation, so it can be a training target
instead of an input: a logistic head on the actor's last GRU state predicts the phase (0 before
the first contact, 1 from it on), and its cross-entropy, added to the actor loss with weight
`iil.phase_reading_weight`, shapes the recurrent state the actor's MLP head acts on. This is the
auxiliary-task form of privileged information (Lample & Chaplot 2017, arXiv:1609.05521, trained
a DRQN to predict game features it could not be given at test time; Jaderberg et al. 2017,
arXiv:1611.05397, auxiliary tasks on a recurrent agent's state). Nothing changes at run time:
the head is never used to act, `jaxiil export` leaves it out, and the exported actor is the same
network as any other; unless `iil.phase_gate` makes the reading the gate of a second action head
(jaxiil.agents.phase_gate), which is then exported with it.

The head's parameters live in the actor's parameter tree under their own flax collection,
`actor_params["phase_reader"] = {"kernel": (H,), "bias": ()}`, beside `"params"`: flax's
`apply` ignores a collection the module does not use, so the actor, the optimiser (one Adam over
the whole tree), the checkpoints and the weight averaging carry the head without knowing of it,
and a run without the head keeps its old parameter tree exactly.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp

COLLECTION = "phase_reader"


def attach(actor_params: Any, key: jax.Array, hidden: int) -> Any:
    """The actor's parameters with a fresh phase head on its last GRU state of size `hidden`
    (a normal kernel of variance 1/H, zero bias: a logit near 0, p = 0.5, at the start)."""
    if COLLECTION in actor_params:
        return actor_params
    kernel = jax.random.normal(key, (hidden,), jnp.float32) / jnp.sqrt(float(hidden))
    return {**actor_params, COLLECTION: {"kernel": kernel, "bias": jnp.zeros((), jnp.float32)}}


def logits(actor_params: Any, state: jax.Array) -> jax.Array:
    """The phase logit (...,) from the actor's last GRU state `state` (..., H)."""
    head = actor_params[COLLECTION]
    return state @ head["kernel"] + head["bias"]


def reading_loss(
    logit: jax.Array, phase: jax.Array, valid: jax.Array
) -> tuple[jax.Array, dict[str, jax.Array]]:
    """Binary cross-entropy of the phase read off the state, over the valid transitions.

    Args:
        logit: (...) the head's logit.
        phase: (...) int, 0 before the first contact, 1 from it on.
        valid: (...) 1 for real transitions.

    Returns:
        the mean cross-entropy `softplus(l) - y l` (log 2 at l = 0), and metrics: that loss,
        and the share of steps read right (p > 0.5 against the phase) before the first
        contact and from it on (NaN where a batch has none).
    """
    y = (phase == 1).astype(jnp.float32)
    valid = valid.astype(jnp.float32)
    bce = jax.nn.softplus(logit) - y * logit
    loss = jnp.sum(valid * bce) / jnp.maximum(jnp.sum(valid), 1.0)
    right = ((logit > 0) == (y > 0.5)).astype(jnp.float32)

    def share(mask):
        n = jnp.sum(mask)
        return jnp.where(n > 0, jnp.sum(mask * right) / jnp.maximum(n, 1.0), jnp.nan)

    return loss, {
        "phase_reading_loss": loss,
        "phase_read_before": share(valid * (1.0 - y)),
        "phase_read_after": share(valid * y),
    }
