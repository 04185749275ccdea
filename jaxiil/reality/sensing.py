"""Sensing effects on the IMU streams: mounting misalignment, the Madgwick filter, latency.

Per control step the arm gives S samples (`sensors.raw`): raw readings (S, 4, 6)
(accelerometer m/s^2, gyroscope rad/s, element frame) and exact orientations (S, 4, 3, 3)
(element -> world). In order:

0. the gyroscope's reading is its mean rate over each sample period (the chip's digital
   low-pass filter), log(R_prev^T R) / dt from the exact orientations: an instantaneous rate
   sampled at 40 Hz aliases the arm's fast vibration modes into a drifting integral;
1. misalignment: the chip is glued rotated by `mount`: R_sensor = R_element mount, and the
   chip reads vectors in its own frame, v_sensor = mount^T v_element;
2. filter (when on): the chip's readings plus bias and noise go through a Madgwick filter
   whose output replaces the exact orientation;
3. latency: the orientation the policy receives at time t is the stream at t - latency,
   interpolated along the geodesic between the two neighbouring samples; a history of `H`
   samples (newest first) carries it across steps.

`SenseState` is the per-sensor memory of these effects; `sense_step` advances it by one
control step. The same function runs inside `RealityEnv.step` and on the nominal replay's
streams in the diagnosis (`sense_sequence`), so both mean the same thing.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
from flax import struct

from jaxiil.reality import madgwick, rotations
from jaxiil.reality.actuation import delay_position
from jaxiil.reality.effect_params import ACCEL_NOISE, GYRO_NOISE, EffectParams, at_magnitude
from jaxiil.reality.effects import SPECS


@struct.dataclass
class SenseState:
    """Memory of the sensing effects.

    Attributes:
      quat: (4, 4) Madgwick quaternion per sensor (sensor -> world).
      history: (H, 4, 3, 3) sensed orientations of the last H samples, newest first.
      last_true: (4, 3, 3) exact element orientations at the last sample (the gyro's mean rate).
      key: PRNG key of the sensor noise.
    """

    quat: jax.Array
    history: jax.Array
    last_true: jax.Array
    key: jax.Array


def history_length(control_dt: float, samples_per_step: int) -> int:
    """Samples kept for the largest allowed sensor latency (plus one to interpolate)."""
    sample_dt = control_dt / samples_per_step
    return int(math.ceil(1e-3 * SPECS["sensor_latency"].allowed[1] / sample_dt)) + 2


def init_sense(effects: EffectParams, r0: jax.Array, h: int) -> tuple[jax.Array, SenseState]:
    """Sensed orientations at rest and the initial memory.

    The filter starts at the true (misaligned) orientation, as if the stationary calibration
    had aligned it, and the history holds that orientation (the arm was at rest before t = 0).

    Args:
      effects: the resolved effects; r0: (4, 3, 3) exact element orientations; h: history length.
    Returns:
      ((4, 3, 3) sensed orientations, SenseState).
    """
    r = r0 @ effects.mount
    state = SenseState(
        quat=rotations.matrix_to_quat(r),
        history=jnp.broadcast_to(r, (h, *r.shape)),
        last_true=r0,
        key=effects.noise_key,
    )
    return r, state


def _delayed(history: jax.Array, latency: jax.Array, sample_dt: float) -> jax.Array:
    """The orientation `latency` seconds before the newest sample, (4, 3, 3)."""
    h = history.shape[0]
    pos = delay_position(latency / sample_dt, h)
    i = jnp.floor(pos).astype(jnp.int32)
    f = pos - i
    r_a = jnp.take(history, i, axis=0)
    r_b = jnp.take(history, i + 1, axis=0)
    r = rotations.slerp(r_a, r_b, jnp.broadcast_to(f, r_a.shape[:-2]))
    return at_magnitude(latency > 0, r, history[0])


def sense_step(
    effects: EffectParams,
    state: SenseState,
    raw: jax.Array,
    orientations: jax.Array,
    sample_dt: float,
) -> tuple[jax.Array, jax.Array, SenseState]:
    """One control step of the sensing effects.

    Args:
      effects: resolved effects.
      state: the memory.
      raw: (S, 4, 6) exact readings in the element frame (the gyro part is replaced by the
        mean rate over each sample period, item 0 of the module docstring).
      orientations: (S, 4, 3, 3) exact element orientations at the samples.
      sample_dt: seconds between samples.
    Returns:
      (sensed orientation at the step's end (4, 3, 3), what the chips read (S, 4, 6),
       the new memory).
    """
    mount = effects.mount
    prev = jnp.concatenate([state.last_true[None], orientations[:-1]], axis=0)
    rate = rotations.log_so3(jnp.swapaxes(prev, -1, -2) @ orientations) / sample_dt
    r_chip = orientations @ mount  # (S, 4, 3, 3)
    acc = jnp.einsum("kji,skj->ski", mount, raw[..., :3])  # mount^T v
    gyro = jnp.einsum("kji,skj->ski", mount, rate)
    key, k_g, k_a = jax.random.split(state.key, 3)
    on = effects.filter_on > 0
    noise_g = effects.noise * GYRO_NOISE * jax.random.normal(k_g, gyro.shape, gyro.dtype)
    noise_a = effects.noise * ACCEL_NOISE * jax.random.normal(k_a, acc.shape, acc.dtype)
    gyro_read = jnp.where(on, gyro + effects.gyro_bias + noise_g, gyro)
    acc_read = jnp.where(on, acc + noise_a, acc)

    def filter_sample(q, sample):
        g, a = sample
        q = jax.vmap(madgwick.update, in_axes=(0, 0, 0, None, None))(
            q, g, a, sample_dt, effects.beta
        )
        return q, q

    quat, qs = jax.lax.scan(filter_sample, state.quat, (gyro_read, acc_read))
    r_filter = rotations.quat_to_matrix(qs)
    sensed = jnp.where(on, r_filter, r_chip)  # (S, 4, 3, 3)
    s = sensed.shape[0]
    history = jnp.concatenate([sensed[::-1], state.history[:-s]], axis=0)
    obs = _delayed(history, effects.sensor_latency, sample_dt)
    new = SenseState(
        quat=jnp.where(on, quat, state.quat),
        history=history,
        last_true=orientations[-1],
        key=key,
    )
    chips = jnp.concatenate([acc_read, gyro_read], axis=-1)
    return obs, chips, new


def sense_sequence(
    effects: EffectParams,
    r0: jax.Array,
    raw: jax.Array,
    orientations: jax.Array,
    sample_dt: float,
    h: int,
) -> jax.Array:
    """The observations a log holds, from the exact streams of a whole trial.

    Args:
      r0: (4, 3, 3) exact orientations at rest; raw: (K, S, 4, 6); orientations (K, S, 4, 3, 3).
    Returns:
      (K, 4, 3, 3): the sensed orientation before each of the K actions (the first at rest).
    """
    # the env's streams are float32 by contract; the rest orientation comes from the rod
    # state (float64 under jax_enable_x64): one dtype for the scan's carry
    first, state = init_sense(effects, r0.astype(orientations.dtype), h)

    def step(st, x):
        obs, _, st = sense_step(effects, st, x[0], x[1], sample_dt)
        return st, obs

    _, after = jax.lax.scan(step, state, (raw, orientations))
    return jnp.concatenate([first[None], after[:-1]], axis=0)
