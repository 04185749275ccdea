"""Physics-level effects: how an effect set changes the env's `EnvParams`.

- stiffness: E and G scale by (1 + s) (the env multiplies the unit-modulus rod's stiffnesses by
  the drawn E, so the unit rod's are scaled);
- damping: the damping rate's range scales by (1 + d);
- imu_mass: m per IMU at its element, half on each of the element's nodes (gravity and
  translational inertia), its rotational inertia as a 15 mm board (m l^2 / 12 about each axis);
- precurvature: rest curvature (kappa_1, kappa_2, 0) at every interior node;
- tendon_slack: the natural tendon length grows by the slack;
- tendon_friction: the channel's capstan coefficient (the env's `tendon_friction` hook);
- base_lag: the base PID re-designed (`jaxiil.arm.base.design_gains`, here in jnp) for the
  nominal settling time plus the lag, same overshoot and pole ratio.

A body effect changes the arm's rest: the rest state is re-settled as the env does it
(`jaxiil.arm.env._settle`, hanging under gravity with heavy damping) and the tendons' natural
lengths re-measured on it (the tendons were installed on the arm as built). Every change is an
exact identity at zero magnitude (the nominal values are selected, not recomputed), with the
effected formula's derivative kept there (`effect_params.at_magnitude`).
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp

from jaxiil import rod
from jaxiil.arm import env as arm_env
from jaxiil.arm import tendons
from jaxiil.arm.config import ArmEnvConfig, _as_range
from jaxiil.reality.effect_params import EffectParams, at_magnitude

IMU_BOARD = 0.015  # m, side of an IMU board (its rotational inertia)

_STRAIGHT: dict = {}


def _straight_state(cfg: ArmEnvConfig):
    """The straight, unsettled arm the env settles from (cached per config)."""
    if cfg not in _STRAIGHT:
        with jax.ensure_compile_time_eval():  # concrete arrays even when first asked in a trace
            _STRAIGHT[cfg] = _make_straight(cfg)
    return _STRAIGHT[cfg]


def _make_straight(cfg: ArmEnvConfig):
    arm = cfg.arm
    start = (cfg.base.start[0], cfg.base.start[1], arm.base_height)
    e_lo, e_hi = _as_range(arm.youngs_modulus)
    _, straight = rod.straight_rod(
        arm.n_elem, arm.length, arm.radius, arm.density, 1.0, arm.shear_ratio(), base=start
    )
    return straight, 0.5 * (e_lo + e_hi)


def _gains(cfg: ArmEnvConfig, lag: jax.Array):
    """kp, ki, kd of the base PID for settling time t_s + lag (jaxiil.arm.base.design_gains)."""
    bc = cfg.base
    log_os = math.log(bc.overshoot)
    zeta = -log_os / math.sqrt(math.pi**2 + log_os**2)
    omega = 4.0 / (zeta * (bc.settling_time + lag))
    p = bc.integral_pole_ratio * zeta * omega
    return omega**2 + 2 * zeta * omega * p, p * omega**2, p + 2 * zeta * omega


def body_changed(effects: EffectParams) -> jax.Array:
    """() bool: does any body effect change the arm's rest?"""
    return (effects.stiffness != 0) | (effects.imu_mass != 0) | jnp.any(effects.precurvature != 0)


def apply_effects(
    cfg: ArmEnvConfig,
    elements: tuple[int, ...],
    params: arm_env.EnvParams,
    effects: EffectParams,
    resettle: bool = True,
) -> arm_env.EnvParams:
    """The EnvParams of the arm with the physics-level effects (traceable, vmappable).

    Args:
      cfg: the env's config (static); elements: the IMU elements (static).
      params: nominal EnvParams.
      effects: resolved effects.
      resettle: re-settle the rest state when a body effect is on (static; False skips the
        settling simulation, e.g. when no body effect can be on).
    Returns:
      EnvParams.
    """
    unit = params.rod_unit
    scale = 1.0 + effects.stiffness
    node_add = jnp.zeros_like(unit.node_mass)
    inertia_add = jnp.zeros_like(unit.inertia)
    for e in elements:
        node_add = node_add.at[e].add(0.5 * effects.imu_mass).at[e + 1].add(0.5 * effects.imu_mass)
        inertia_add = inertia_add.at[:, e].add(effects.imu_mass * IMU_BOARD**2 / 12.0)
    kappa = jnp.concatenate([effects.precurvature, jnp.zeros(1, effects.precurvature.dtype)])
    new_unit = unit.replace(
        shear_stiffness=unit.shear_stiffness * scale,
        bend_stiffness=unit.bend_stiffness * scale,
        node_mass=unit.node_mass + node_add,
        inertia=unit.inertia + inertia_add,
        rest_kappa=unit.rest_kappa + kappa[:, None],
    )
    ranges = params.ranges.replace(damping=params.ranges.damping * (1.0 + effects.damping))
    kp, ki, kd = _gains(cfg, effects.base_lag)
    lagged = effects.base_lag != 0
    rest = params.rest_rod
    rest_length = params.tendon_rest_length
    if resettle:
        straight, e_mid = _straight_state(cfg)
        settle_params = new_unit.replace(
            shear_stiffness=new_unit.shear_stiffness * e_mid,
            bend_stiffness=new_unit.bend_stiffness * e_mid,
        )
        n_settle = int(round(cfg.task.settle_time / cfg.task.dt))
        settled = arm_env._settle(settle_params, straight, cfg.task.dt, n_settle)
        changed = body_changed(effects)
        rest = at_magnitude(changed, settled, rest)
        base = params.base_start
        remeasured = (
            tendons.path_lengths(
                settled, params.tendon_offsets, params.tendon_anchors, base, params.base_directors
            )
            + cfg.tendons.slack
        )
        rest_length = at_magnitude(changed, remeasured, rest_length)
    return params.replace(
        ranges=ranges,
        rod_unit=new_unit,
        rest_rod=rest,
        tendon_rest_length=rest_length + effects.tendon_slack,
        tendon_friction=params.tendon_friction + effects.tendon_friction,
        kp=at_magnitude(lagged, kp, params.kp),
        ki=at_magnitude(lagged, ki, params.ki),
        kd=at_magnitude(lagged, kd, params.kd),
    )
