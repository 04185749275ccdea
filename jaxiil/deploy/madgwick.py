"""Orientation of one six-axis IMU: a Madgwick filter (gyro + accelerometer, no magnetometer).

Madgwick, Harrison & Vaidyanathan 2011, "Estimation of IMU and MARG orientation using a gradient
descent algorithm", the IMU (6-axis) variant. Conventions used throughout jaxiil/deploy:

- a quaternion is `q = [w, x, y, z]`, unit norm;
- `R(q)` maps sensor-frame vectors to the world frame: `v_world = R(q) @ v_sensor`;
- the world frame has z up; an accelerometer at rest reads `R(q).T @ [0, 0, +g]` (the specific
  force points up); the yaw about z is unobservable without a magnetometer and is fixed at zero by
  the stationary calibration (`orientation_from_gravity`).

Why the gyro step is an exact exponential: at 38 Hz a first-order (Euler) integration of
`q_dot = q * [0, w] / 2` makes a relative error of order (|w| dt)^2 per step; the exponential is
exact for a rate constant over the sample and costs the same.
"""

from __future__ import annotations

import numpy as np

from ..errors import InputError

# the paper's value range: 0.033 (Madgwick's recommendation for slow motion) to ~0.1
DEFAULT_BETA = 0.05


def quat_mul(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Hamilton product p ⊗ q of two (4,) quaternions [w, x, y, z]."""
    pw, px, py, pz = p
    qw, qx, qy, qz = q
    return np.array(
        [
            pw * qw - px * qx - py * qy - pz * qz,
            pw * qx + px * qw + py * qz - pz * qy,
            pw * qy - px * qz + py * qw + pz * qx,
            pw * qz + px * qy - py * qx + pz * qw,
        ]
    )


def quat_exp(rotvec: np.ndarray) -> np.ndarray:
    """The unit quaternion of a (3,) rotation vector (axis times angle, radians)."""
    angle = float(np.linalg.norm(rotvec))
    if angle < 1e-12:
        return np.array([1.0, 0.5 * rotvec[0], 0.5 * rotvec[1], 0.5 * rotvec[2]])
    s = np.sin(0.5 * angle) / angle
    return np.array([np.cos(0.5 * angle), s * rotvec[0], s * rotvec[1], s * rotvec[2]])


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """(3, 3) rotation matrix R(q) of a (4,) unit quaternion (sensor -> world)."""
    w, x, y, z = q / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def orientation_from_gravity(accel: np.ndarray) -> np.ndarray:
    """The zero-yaw orientation of a sensor at rest from its mean accelerometer reading.

    The smallest rotation taking the measured "up" (sensor frame) onto world z, so that the
    world's x axis is the sensor's x axis projected on the horizontal plane.

    Args:
      accel: (3,) mean accelerometer reading, m/s², sensor frame.

    Returns:
      (4,) unit quaternion q with R(q) @ accel/|accel| = [0, 0, 1].
    """
    norm = float(np.linalg.norm(accel))
    if not norm > 1e-6:
        raise InputError("IMU calibration: accelerometer reads zero; no gravity to align to")
    u = np.asarray(accel, float) / norm
    cos = u[2]
    if cos < -1.0 + 1e-9:
        # upside down: any half-turn about a horizontal axis works; take the sensor's x axis
        return np.array([0.0, 1.0, 0.0, 0.0])
    q = np.array([1.0 + cos, u[1], -u[0], 0.0])  # [1 + u.z, u x z]
    return q / np.linalg.norm(q)


class Madgwick:
    """One IMU's orientation, updated sample by sample.

    Attributes:
      q: (4,) current unit quaternion (sensor -> world).
      beta: gradient-step gain, rad/s (how fast gravity corrects gyro drift).
    """

    def __init__(self, q0: np.ndarray | None = None, beta: float = DEFAULT_BETA):
        if not beta >= 0:
            raise InputError(f"Madgwick: beta must be >= 0, got {beta}")
        self.beta = float(beta)
        self.q = np.array([1.0, 0.0, 0.0, 0.0]) if q0 is None else np.asarray(q0, float).copy()
        self.q /= np.linalg.norm(self.q)

    def update(self, gyro: np.ndarray, accel: np.ndarray, dt: float) -> np.ndarray:
        """Advances the orientation by one sample.

        Args:
          gyro: (3,) angular velocity, rad/s, sensor frame (bias already removed).
          accel: (3,) specific force, m/s², sensor frame (any scale: only its direction counts).
          dt: seconds since the previous sample (> 0).

        Returns:
          (4,) the new quaternion.
        """
        q = quat_mul(self.q, quat_exp(np.asarray(gyro, float) * dt))
        a_norm = float(np.linalg.norm(accel))
        if a_norm > 1e-9 and self.beta > 0:
            ax, ay, az = np.asarray(accel, float) / a_norm
            w, x, y, z = q
            # f(q) = R(q)^T e_z - a: the predicted minus the measured "up" in the sensor frame
            f = np.array(
                [2 * (x * z - w * y) - ax, 2 * (w * x + y * z) - ay, 2 * (0.5 - x * x - y * y) - az]
            )
            jac = np.array(
                [
                    [-2 * y, 2 * z, -2 * w, 2 * x],
                    [2 * x, 2 * w, 2 * z, 2 * y],
                    [0.0, -4 * x, -4 * y, 0.0],
                ]
            )
            grad = jac.T @ f
            g_norm = float(np.linalg.norm(grad))
            # at the optimum the gradient vanishes and its direction is undefined: skip the step
            if g_norm > 1e-12:
                q = q - self.beta * dt * grad / g_norm
        self.q = q / np.linalg.norm(q)
        return self.q

    @property
    def matrix(self) -> np.ndarray:
        """(3, 3) R(q), sensor -> world."""
        return quat_to_matrix(self.q)


def rotation_angle(r_a: np.ndarray, r_b: np.ndarray) -> float:
    """The angle, radians, of the rotation between two (3, 3) rotation matrices."""
    c = (np.trace(r_a.T @ r_b) - 1.0) / 2.0
    return float(np.arccos(np.clip(c, -1.0, 1.0)))
