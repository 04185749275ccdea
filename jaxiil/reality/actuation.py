"""Command-level actuation effects: actuator latency and servo backlash (tendon channels).

The env holds an action over its control step, so both act on the tendon commands (in the
action's [-1, 1] units) once per step:

- latency d: the command reaching the servos is the one sent d seconds ago; a delay of a
  fraction f of a step blends the two commands that share the step, (1 - f) a_{k-i} +
  f a_{k-i-1}, the step's mean of the delayed piecewise-constant command (i = floor(d / T));
- backlash of width w (metres of spool travel, 2 w / max_pull in command units): the tendon's
  effective command e stays inside a band [c - w/2, c + w/2] around the command c and moves
  only when pushed by its edge, e_k = clip(e_{k-1}, c_k - w/2, c_k + w/2), so a reversal
  needs w of travel before the tendon moves.

The base channels pass unchanged (the base's own lag is `base_lag`, a physics effect).
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
from flax import struct

from jaxiil.reality.effect_params import EffectParams, at_magnitude
from jaxiil.reality.effects import SPECS

RELEASED = -1.0  # the tendon command of a fully released spool (the env's rest)


@struct.dataclass
class ActuationState:
    """Memory of the actuation effects.

    Attributes:
      sent: (L, 2) tendon commands sent at the last L steps, newest first.
      effective: (2,) the tendon command after the backlash at the last step.
    """

    sent: jax.Array
    effective: jax.Array


def delay_length(control_dt: float) -> int:
    """Commands kept for the largest allowed actuator latency (plus one to interpolate)."""
    return int(math.ceil(1e-3 * SPECS["actuator_latency"].allowed[1] / control_dt)) + 2


def delay_position(steps: jax.Array, length: int) -> jax.Array:
    """A delay in samples, non-negative, kept inside a delay line of `length` entries.

    Not `jnp.clip`: at a zero delay its lower bound ties with the value and `max` splits the
    derivative in half there; a delay is never negative, so only the upper end is bounded.
    """
    return jnp.minimum(jnp.where(steps >= 0.0, steps, 0.0), length - 1.0 - 1e-6)


def band(x: jax.Array, lo: jax.Array, hi: jax.Array) -> jax.Array:
    """x moved into [lo, hi] (lo <= hi), by selection rather than `jnp.clip`.

    At a zero band width lo == hi, and clip's `min(max(x, lo), hi)` ties and averages the
    derivatives of both edges to zero; selecting the edge x lies beyond keeps its derivative.
    """
    return jnp.where(x < lo, lo, jnp.where(x > hi, hi, x))


def init_actuation(length: int) -> ActuationState:
    """Released tendons before t = 0."""
    return ActuationState(
        sent=jnp.full((length, 2), RELEASED, jnp.float32),
        effective=jnp.full((2,), RELEASED, jnp.float32),
    )


def actuate(
    effects: EffectParams,
    state: ActuationState,
    action: jax.Array,
    control_dt: float,
    max_pull: jax.Array,
) -> tuple[jax.Array, ActuationState]:
    """The action the arm executes this step, and the new memory.

    Args:
      action: (4,) the policy's action in [-1, 1] (already cleaned).
      max_pull: () the servos' range, metres (converts the backlash to command units).
    Returns:
      ((4,) executed action, ActuationState).
    """
    sent = jnp.concatenate([action[None, :2], state.sent[:-1]], axis=0)
    pos = delay_position(effects.actuator_latency / control_dt, sent.shape[0])
    i = jnp.floor(pos).astype(jnp.int32)
    f = pos - i
    delayed = (1.0 - f) * jnp.take(sent, i, axis=0) + f * jnp.take(sent, i + 1, axis=0)
    delayed = at_magnitude(effects.actuator_latency > 0, delayed, action[:2])
    half = effects.backlash / max_pull  # w / 2 in command units (2 w / max_pull) / 2
    effective = band(state.effective, delayed - half, delayed + half)
    effective = at_magnitude(effects.backlash > 0, effective, delayed)
    out = jnp.concatenate([effective, action[2:]])
    return out, ActuationState(sent=sent, effective=effective)
