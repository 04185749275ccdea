"""The base: a 3-axis PID moving the arm's clamp towards a target position.

The base (the manipulator's end effector) is modelled per axis as a unit mass driven by the
controller's acceleration command, the rigid manipulator's own dynamics being fast by
comparison. The controller is a PID in I-PD form (setpoint weights b = c = 0, Astrom &
Hagglund, Advanced PID Control, 2006, sec. 3.4): proportional and derivative act on the
measured position, the integral on the error,

    u = K_i int(r - x) dt - K_p x - K_d dx/dt,

so that a step of the target gives the closed loop r -> x = K_i / (s^3 + K_d s^2 + K_p s + K_i)
with no zeros. Its poles are placed at a damped pair (zeta, omega) from the requested
overshoot and 2 % settling time, and a real pole alpha zeta omega faster:

    zeta = -ln(OS) / sqrt(pi^2 + ln(OS)^2),   omega = 4 / (zeta t_s),   p = alpha zeta omega,
    K_d = p + 2 zeta omega,   K_p = omega^2 + 2 zeta omega p,   K_i = p omega^2.

The integrator starts at K_p x0 / K_i, so a base at rest on its target stays there.
Integrated with semi-implicit Euler at the rod's substep.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
from flax import struct


class PIDGains(NamedTuple):
    """Gains of the I-PD controller (per unit mass): kp 1/s^2, ki 1/s^3, kd 1/s."""

    kp: float
    ki: float
    kd: float


def design_gains(settling_time: float, overshoot: float, pole_ratio: float = 5.0) -> PIDGains:
    """Gains placing the closed-loop poles for a step overshoot and 2 % settling time.

    Args:
      settling_time: t_s of the dominant pair, seconds (4 / (zeta omega)).
      overshoot: fractional overshoot OS of the dominant pair, in (0, 1).
      pole_ratio: alpha, the real pole at alpha * zeta * omega.
    Returns:
      the gains.
    """
    log_os = math.log(overshoot)
    zeta = -log_os / math.sqrt(math.pi**2 + log_os**2)
    omega = 4.0 / (zeta * settling_time)
    p = pole_ratio * zeta * omega
    return PIDGains(kp=omega**2 + 2 * zeta * omega * p, ki=p * omega**2, kd=p + 2 * zeta * omega)


@struct.dataclass
class BaseState:
    """State of the base and its controller.

    Attributes:
      position: clamp position, (3,), metres.
      velocity: clamp velocity, (3,), m/s.
      integral: the controller's integral of the error, (3,), m s.
      target: the position the PID tracks, (3,), metres.
    """

    position: jax.Array
    velocity: jax.Array
    integral: jax.Array
    target: jax.Array


def base_at(position: jax.Array, gains: PIDGains) -> BaseState:
    """A base at rest on its target at `position` (3,)."""
    position = jnp.asarray(position)
    zeros = jnp.zeros_like(position)
    return BaseState(
        position=position,
        velocity=zeros,
        integral=position * (gains.kp / gains.ki),
        target=position,
    )


def pid_step(base: BaseState, gains: PIDGains, dt) -> BaseState:
    """One substep: acceleration from the controller, then velocity, then position."""
    error = base.target - base.position
    integral = base.integral + error * dt
    accel = gains.ki * integral - gains.kp * base.position - gains.kd * base.velocity
    velocity = base.velocity + accel * dt
    return base.replace(
        position=base.position + velocity * dt, velocity=velocity, integral=integral
    )


def move_target(
    target: jax.Array, command_xy: jax.Array, speed, control_dt, lo_xy: jax.Array, hi_xy: jax.Array
) -> jax.Array:
    """Move the target's x, y by command * speed * control_dt inside the workspace; z held.

    Args:
      target: (3,) metres; command_xy: (2,) in [-1, 1]; lo_xy, hi_xy: (2,) bounds.
    Returns:
      the new target, (3,).
    """
    xy = jnp.clip(target[:2] + jnp.clip(command_xy, -1.0, 1.0) * speed * control_dt, lo_xy, hi_xy)
    return jnp.concatenate([xy, target[2:]])
