"""The exploration and grasp rewards of one control step (weights from `RewardConfig`).

Exploration (before and regardless of contact):
    r_exp = w_cell * (newly visited cells) - w_osc * (tip oscillation, m/s)
            - w_exp_knock * [the object has just fallen over]
with the tip oscillation the standard deviation over the step of the tip's velocity relative
to the base (steady sweeping is free; shaking the tip is not). The knock-over term is beyond
the paper (its weight is 0 by default): a search that topples what it finds leaves nothing to
grasp, and the paper's exploration reward does not see the object.

Grasp:
    r_grasp = w_contact * (share of elements in contact now and at the previous step)
            + w_enclosure * (gain of the best enclosure so far, in turns)
            - w_force * sum_e max(|F_e| - F_limit, 0)
            - w_knock * [the object has just fallen over]
            - w_loss * [there was contact at the previous step and there is none now]
            + w_success * [the lift test just succeeded]
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct


@struct.dataclass
class RewardWeights:
    """Reward weights as arrays (a pytree, so they can be vmapped); see `RewardConfig`."""

    new_cell: jax.Array
    tip_oscillation: jax.Array
    exploration_knock_over: jax.Array
    exploration_encounter: jax.Array
    contact: jax.Array
    enclosure: jax.Array
    force: jax.Array
    force_limit: jax.Array
    knock_over: jax.Array
    contact_loss: jax.Array
    success: jax.Array
    exploration_scale: jax.Array
    grasp_scale: jax.Array


def weights_from_config(cfg) -> RewardWeights:
    """RewardWeights of a `RewardConfig`."""
    return RewardWeights(
        **{f: jnp.asarray(getattr(cfg, f), jnp.float32) for f in RewardWeights.__dataclass_fields__}
    )


def exploration(
    w: RewardWeights, new_cells, tip_oscillation, knocked_now=False, encounter_now=False
) -> jax.Array:
    """r_exp of one step, () float32.

    Args:
      new_cells: () cells of the coverage grid first visited this step.
      tip_oscillation: () m/s, the tip's velocity jitter relative to the base.
      knocked_now: () bool, the object fell over this step.
      encounter_now: () bool, the encounter began this step (once an episode: the first
        contact, or the first firm push where `task.encounter_force` is set).
    """
    r = (
        w.new_cell * new_cells
        - w.tip_oscillation * tip_oscillation
        - w.exploration_knock_over * knocked_now
        + w.exploration_encounter * encounter_now
    )
    return r.astype(jnp.float32)


def grasp(
    w: RewardWeights,
    contact_now,
    contact_prev,
    force_norm,
    enclosure_gain,
    knocked_now,
    success_now,
) -> jax.Array:
    """r_grasp of one step, () float32.

    Args:
      contact_now, contact_prev: (n,) bool, elements touching the object.
      force_norm: (n,) N, contact force on each element.
      enclosure_gain: () turns gained over the best enclosure so far (>= 0).
      knocked_now, success_now: () bool events of this step.
    """
    stable = jnp.mean((contact_now & contact_prev).astype(jnp.float32))
    excess = jnp.sum(jnp.maximum(force_norm - w.force_limit, 0.0))
    lost = jnp.any(contact_prev) & ~jnp.any(contact_now)
    r = (
        w.contact * stable
        + w.enclosure * enclosure_gain
        - w.force * excess
        - w.knock_over * knocked_now
        - w.contact_loss * lost
        + w.success * success_now
    )
    return r.astype(jnp.float32)
