"""`EffectParams`: the resolved, traceable form of an effect set (what the reality model runs on).

Every field is an array, so a batch of effect parameters is a `jax.vmap` away (the diagnosis
sweeps magnitudes that way). The all-zero/identity value (`nominal_effects`) is the nominal
simulator exactly: each effect's transform is the identity there, bit for bit.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from jaxiil.reality import rotations
from jaxiil.reality.effects import DEFAULT_BETA, N_IMU, EffectSet

# datasheet-level white noise of the LSM6DSOX at ~40 Hz sampling (3.8 mdps/sqrt(Hz) gyro,
# 70 ug/sqrt(Hz) accelerometer, over a ~20 Hz bandwidth), per sample, one sigma
GYRO_NOISE = math.radians(0.017)  # rad/s
ACCEL_NOISE = 3.1e-3  # m/s^2


@struct.dataclass
class EffectParams:
    """Resolved effects, one reality (vmap for many).

    Attributes:
      mount: (4, 3, 3) rotation of each IMU relative to its element: R_sensor = R_element mount.
      filter_on: () 1.0 when the orientation comes from the Madgwick filter, 0.0 exact frames.
      gyro_bias: (4, 3) gyroscope bias per sensor, rad/s, sensor frame.
      noise: () scale of the datasheet noise (0: none).
      beta: () Madgwick gain, rad/s.
      sensor_latency: () s; actuator_latency: () s.
      backlash: () m, width of the servo backlash band; tendon_slack: () m extra tendon length.
      tendon_friction: () capstan mu.
      base_lag: () s added to the base PID's settling time.
      stiffness: () relative change of E and G; damping: () relative change of nu.
      precurvature: (2,) rest curvature (kappa_1, kappa_2) in the material frame, 1/m.
      imu_mass: () kg per IMU.
      noise_key: PRNG key of the sensor noise.
    """

    mount: jax.Array
    filter_on: jax.Array
    gyro_bias: jax.Array
    noise: jax.Array
    beta: jax.Array
    sensor_latency: jax.Array
    actuator_latency: jax.Array
    backlash: jax.Array
    tendon_slack: jax.Array
    tendon_friction: jax.Array
    base_lag: jax.Array
    stiffness: jax.Array
    damping: jax.Array
    precurvature: jax.Array
    imu_mass: jax.Array
    noise_key: jax.Array


def nominal_effects() -> EffectParams:
    """No effect: the nominal simulator."""
    z = jnp.zeros((), jnp.float32)
    return EffectParams(
        mount=jnp.broadcast_to(jnp.eye(3, dtype=jnp.float32), (N_IMU, 3, 3)),
        filter_on=z,
        gyro_bias=jnp.zeros((N_IMU, 3), jnp.float32),
        noise=z,
        beta=jnp.asarray(DEFAULT_BETA, jnp.float32),
        sensor_latency=z,
        actuator_latency=z,
        backlash=z,
        tendon_slack=z,
        tendon_friction=z,
        base_lag=z,
        stiffness=z,
        damping=z,
        precurvature=jnp.zeros(2, jnp.float32),
        imu_mass=z,
        noise_key=jax.random.PRNGKey(0),
    )


def at_magnitude(on: jax.Array, effected, nominal):
    """`where(on, effected, nominal)` that keeps the effect's derivative at zero magnitude.

    With `on` false (the magnitude is zero) the value is `nominal` bit for bit (the nominal
    simulator exactly: effected - stop_gradient(effected) is an exact zero), but its derivative
    is the effected formula's alone, so a gradient fit that starts at the nominal value still
    sees which way the effect moves the loss (a plain where would give a zero derivative in
    the magnitude there).
    Trees of arrays are selected leaf by leaf.
    """

    def pick(e, n):
        if not jnp.issubdtype(jnp.result_type(e), jnp.inexact):
            return jnp.where(on, e, n)  # flags and counters carry no derivative
        # value n + 0 exactly; derivative de only (the effected formula at zero magnitude
        # depends on everything the nominal value does, so dn is in de already)
        sg = jax.lax.stop_gradient
        return jnp.where(on, e, sg(n) + (e - sg(e)))

    return jax.tree.map(pick, effected, nominal)


def _unit_rows(rng: np.random.Generator, n: int) -> np.ndarray:
    v = rng.normal(size=(n, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def seeded_draws(seed: int) -> dict[str, np.ndarray]:
    """What the effects draw from a seed: misalignment axes (4, 3), bias directions (4, 3),
    the pre-curvature's direction (rad, ()), each from its own stream."""
    ss = np.random.SeedSequence([int(seed), 0x6A61])
    r_axes, r_bias, r_dir = (np.random.default_rng(s) for s in ss.spawn(3))
    return {
        "axes": _unit_rows(r_axes, N_IMU),
        "bias_dirs": _unit_rows(r_bias, N_IMU),
        "direction": float(r_dir.uniform(0.0, 2.0 * math.pi)),
    }


def resolve(effects: EffectSet) -> EffectParams:
    """The EffectParams of an effect set (units converted to SI, seeded draws made)."""
    m = effects.magnitudes
    opt = effects.options
    draws = seeded_draws(effects.seed)
    p = nominal_effects()
    f32 = lambda v: jnp.asarray(v, jnp.float32)  # noqa: E731
    if m.get("imu_misalignment", 0.0):
        axes = np.asarray(opt.get("imu_misalignment", {}).get("axes", draws["axes"]), float)
        angle = math.radians(m["imu_misalignment"])
        p = p.replace(mount=f32(rotations.np_axis_angle(axes, np.full(N_IMU, angle))))
    if m.get("imu_filter", 0.0) or "imu_filter" in opt:
        o = opt.get("imu_filter", {})
        bias = math.radians(m.get("imu_filter", 0.0)) * draws["bias_dirs"]
        p = p.replace(
            filter_on=f32(1.0),
            gyro_bias=f32(bias),
            noise=f32(o.get("noise", 1.0)),
            beta=f32(o.get("beta", DEFAULT_BETA)),
        )
    if m.get("precurvature", 0.0):
        phi = opt.get("precurvature", {}).get("direction_deg")
        phi = draws["direction"] if phi is None else math.radians(phi)
        k = m["precurvature"]
        p = p.replace(precurvature=f32([k * math.cos(phi), k * math.sin(phi)]))
    return p.replace(
        sensor_latency=f32(1e-3 * m.get("sensor_latency", 0.0)),
        actuator_latency=f32(1e-3 * m.get("actuator_latency", 0.0)),
        backlash=f32(1e-3 * m.get("tendon_slack", 0.0)),
        tendon_slack=f32(1e-3 * m.get("tendon_slack", 0.0)),
        tendon_friction=f32(m.get("tendon_friction", 0.0)),
        base_lag=f32(m.get("base_lag", 0.0)),
        stiffness=f32(m.get("stiffness", 0.0)),
        damping=f32(m.get("damping", 0.0)),
        imu_mass=f32(1e-3 * m.get("imu_mass", 0.0)),
        noise_key=jax.random.PRNGKey(int(effects.seed) + 7919),
    )


def with_scalar(p: EffectParams, name: str, value) -> EffectParams:
    """`p` with one scalar-magnitude effect set to `value` (in the CLI unit; traceable).

    For the effects whose scalar fixes a direction through the seed, the direction is kept from
    `p`: imu_misalignment scales the angle of each `mount` rotation, precurvature the length of
    the curvature vector, imu_filter the length of each bias vector (where `p` has none, a
    fixed axis for the first two, e_3 and kappa_1, and no bias for the filter: its value then
    only switches the filter on).
    """
    v = jnp.asarray(value, jnp.float32)
    if name == "imu_misalignment":
        w = rotations.log_so3(p.mount)
        n = jnp.linalg.norm(w, axis=-1, keepdims=True)
        z = jnp.array([0.0, 0.0, 1.0], p.mount.dtype)
        u = jnp.where(n > 1e-9, w / jnp.where(n > 1e-9, n, 1.0), z)
        return p.replace(mount=rotations.exp_so3(u * jnp.deg2rad(v)).astype(p.mount.dtype))
    if name == "imu_filter":
        n = jnp.linalg.norm(p.gyro_bias, axis=-1, keepdims=True)
        u = jnp.where(n > 1e-12, p.gyro_bias / jnp.where(n > 1e-12, n, 1.0), 0.0)
        bias = (u * jnp.deg2rad(v)).astype(p.gyro_bias.dtype)
        return p.replace(filter_on=jnp.ones_like(v), gyro_bias=bias)
    if name == "precurvature":
        n = jnp.linalg.norm(p.precurvature)
        x = jnp.array([1.0, 0.0], p.precurvature.dtype)
        u = jnp.where(n > 1e-12, p.precurvature / jnp.where(n > 1e-12, n, 1.0), x)
        return p.replace(precurvature=(u * v).astype(p.precurvature.dtype))
    if name == "tendon_slack":
        return p.replace(backlash=1e-3 * v, tendon_slack=1e-3 * v)
    scale = {"sensor_latency": 1e-3, "actuator_latency": 1e-3, "imu_mass": 1e-3}.get(name, 1.0)
    field = name
    return p.replace(**{field: scale * v})


def scalar_of(p: EffectParams, name: str) -> float:
    """The CLI-unit scalar of one effect in `p` (mean over sensors for the per-sensor ones)."""
    if name == "imu_misalignment":
        return float(
            np.degrees(np.linalg.norm(rotations.np_log(np.asarray(p.mount)), axis=-1)).mean()
        )
    if name == "imu_filter":
        return float(np.degrees(np.linalg.norm(np.asarray(p.gyro_bias), axis=-1)).mean())
    if name == "precurvature":
        return float(np.linalg.norm(np.asarray(p.precurvature)))
    if name == "tendon_slack":
        return float(1e3 * np.asarray(p.tendon_slack))
    scale = {"sensor_latency": 1e3, "actuator_latency": 1e3, "imu_mass": 1e3}.get(name, 1.0)
    return float(scale * np.asarray(getattr(p, name)))
