"""The four IMUs inside the arm: the policy's observation and what the chips would measure.

Each IMU sits on the centreline at a fraction of the arm's rest length and is glued to the
element there: its axes are the element's directors d1, d2, d3. Its orientation is the
rotation R = Q^T that maps sensor-frame vectors to the world (z up), the convention of
`jaxiil.deploy.madgwick` (v_world = R v_sensor), so the simulated observation and the one the
robot's orientation filter estimates mean the same thing.

The observation is the four R, each flattened row-major, base to tip: 36 numbers and nothing
else.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from jaxiil.rod import math as rm
from jaxiil.rod.types import RodState

OBS_SIZE = 36


def sensor_elements(fractions, n_elem: int) -> tuple[int, ...]:
    """Index of the element holding each IMU (the element whose span contains s = f L)."""
    idx = np.minimum(np.floor(np.asarray(fractions, float) * n_elem), n_elem - 1)
    return tuple(int(i) for i in idx)


def orientations(state: RodState, elements: tuple[int, ...]) -> jax.Array:
    """Sensor-to-world rotation matrices of the IMUs, (4, 3, 3) (single rod)."""
    q = state.Q[:, :, jnp.asarray(elements)]  # (3, 3, 4): rows d_a of each frame
    return jnp.transpose(q, (2, 1, 0))  # R[k] = Q_k^T


def observation(state: RodState, elements: tuple[int, ...]) -> jax.Array:
    """The policy's observation: the IMU rotation matrices row-major, base to tip, (36,) float32."""
    return orientations(state, elements).reshape(-1).astype(jnp.float32)


def measurements(
    prev: RodState, state: RodState, dt, gravity: jax.Array, elements: tuple[int, ...]
) -> jax.Array:
    """What IMU chips would read: specific force and angular rate in the sensor frame.

    The acceleration of each sensor (its element's centre) is the change of its velocity
    between two states dt apart; an accelerometer reads the specific force a - g (at rest:
    +9.81 m/s^2 along the sensor's "up"), a gyroscope the angular velocity, which the rod
    already holds in the material (sensor) frame.

    Args:
      prev, state: the rod at two times dt apart (single rod).
      dt: seconds between them.
      gravity: (3,) m/s^2, world frame.
      elements: the IMU elements.
    Returns:
      (4, 6): accelerometer x, y, z (m/s^2) then gyroscope x, y, z (rad/s), per IMU.
    """
    idx = jnp.asarray(elements)

    def centre_velocity(s):
        return 0.5 * (s.v[:, idx] + s.v[:, idx + 1])

    accel = (centre_velocity(state) - centre_velocity(prev)) / dt
    specific = accel - gravity[:, None]
    q = state.Q[:, :, idx]
    f_sensor = rm.matvec(q, specific)  # world -> sensor frame
    gyro = state.omega[:, idx]
    return jnp.concatenate([f_sensor, gyro], axis=0).T
