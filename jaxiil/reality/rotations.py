"""Rotation helpers for IMU streams, component axes last: (..., 3) vectors, (..., 3, 3) matrices.

JAX versions (traceable, gradient-safe at the identity) and a few numpy ones for the analysis.
A rotation R maps sensor-frame vectors to the world (`jaxiil.arm.imu`); a quaternion is
[w, x, y, z] (`jaxiil.deploy.madgwick`).
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

# below this angle (rad^2) the exponential and logarithm use their Taylor series
_SMALL2 = 1e-8


def hat(w: jnp.ndarray) -> jnp.ndarray:
    """The skew matrix [w]x of (..., 3), (..., 3, 3)."""
    x, y, z = w[..., 0], w[..., 1], w[..., 2]
    o = jnp.zeros_like(x)
    return jnp.stack(
        [jnp.stack([o, -z, y], -1), jnp.stack([z, o, -x], -1), jnp.stack([-y, x, o], -1)], -2
    )


def exp_so3(w: jnp.ndarray) -> jnp.ndarray:
    """Rodrigues: the rotation of rotation vector w (..., 3), (..., 3, 3)."""
    t2 = jnp.sum(w * w, axis=-1)
    small = t2 < _SMALL2
    t2s = jnp.where(small, 1.0, t2)  # double-where: no NaN gradient at w = 0
    t = jnp.sqrt(t2s)
    a = jnp.where(small, 1.0 - t2 / 6.0, jnp.sin(t) / t)
    b = jnp.where(small, 0.5 - t2 / 24.0, (1.0 - jnp.cos(t)) / t2s)
    k = hat(w)
    eye = jnp.eye(3, dtype=w.dtype)
    return eye + a[..., None, None] * k + b[..., None, None] * (k @ k)


def log_so3(r: jnp.ndarray) -> jnp.ndarray:
    """The rotation vector of R (..., 3, 3), (..., 3), angle in [0, pi) (not at pi exactly)."""
    v = 0.5 * jnp.stack(
        [r[..., 2, 1] - r[..., 1, 2], r[..., 0, 2] - r[..., 2, 0], r[..., 1, 0] - r[..., 0, 1]], -1
    )
    s2 = jnp.sum(v * v, axis=-1)  # sin^2(theta)
    c = 0.5 * (jnp.trace(r, axis1=-2, axis2=-1) - 1.0)
    small = s2 < _SMALL2
    s = jnp.sqrt(jnp.where(small, 1.0, s2))
    theta = jnp.arctan2(s, c)
    scale = jnp.where(small, 1.0 + s2 / 6.0, theta / s)
    return scale[..., None] * v


def geodesic(r_a: jnp.ndarray, r_b: jnp.ndarray) -> jnp.ndarray:
    """Angle of the rotation between R_a and R_b, radians, (...)."""
    m = jnp.swapaxes(r_a, -1, -2) @ r_b
    return jnp.linalg.norm(log_so3(m), axis=-1)


def chordal2(r_a: jnp.ndarray, r_b: jnp.ndarray) -> jnp.ndarray:
    """|R_a - R_b|_F^2 = 8 sin^2(theta / 2): smooth everywhere, for losses, (...)."""
    d = r_a - r_b
    return jnp.sum(d * d, axis=(-1, -2))


def slerp(r_a: jnp.ndarray, r_b: jnp.ndarray, f: jnp.ndarray) -> jnp.ndarray:
    """The rotation a fraction f (...) of the way from R_a to R_b along the geodesic."""
    w = log_so3(jnp.swapaxes(r_a, -1, -2) @ r_b)
    return r_a @ exp_so3(f[..., None] * w)


def quat_to_matrix(q: jnp.ndarray) -> jnp.ndarray:
    """R(q) of (..., 4) quaternions [w, x, y, z] (normalised here), (..., 3, 3)."""
    q = q / jnp.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return jnp.stack(
        [
            jnp.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            jnp.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            jnp.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


def matrix_to_quat(r: jnp.ndarray) -> jnp.ndarray:
    """A unit quaternion [w, x, y, z] of R (..., 3, 3), w >= 0 (Shepperd's branch-free form)."""
    # the four candidate formulas; the one with the largest diagonal term is well conditioned
    t = jnp.trace(r, axis1=-2, axis2=-1)
    d = jnp.stack([t, r[..., 0, 0], r[..., 1, 1], r[..., 2, 2]], -1)
    qs = jnp.stack(
        [
            jnp.stack(
                [
                    1 + t,
                    r[..., 2, 1] - r[..., 1, 2],
                    r[..., 0, 2] - r[..., 2, 0],
                    r[..., 1, 0] - r[..., 0, 1],
                ],
                -1,
            ),
            jnp.stack(
                [
                    r[..., 2, 1] - r[..., 1, 2],
                    1 + 2 * r[..., 0, 0] - t,
                    r[..., 0, 1] + r[..., 1, 0],
                    r[..., 0, 2] + r[..., 2, 0],
                ],
                -1,
            ),
            jnp.stack(
                [
                    r[..., 0, 2] - r[..., 2, 0],
                    r[..., 0, 1] + r[..., 1, 0],
                    1 + 2 * r[..., 1, 1] - t,
                    r[..., 1, 2] + r[..., 2, 1],
                ],
                -1,
            ),
            jnp.stack(
                [
                    r[..., 1, 0] - r[..., 0, 1],
                    r[..., 0, 2] + r[..., 2, 0],
                    r[..., 1, 2] + r[..., 2, 1],
                    1 + 2 * r[..., 2, 2] - t,
                ],
                -1,
            ),
        ],
        -2,
    )
    pick = jnp.argmax(d, axis=-1)
    q = jnp.take_along_axis(qs, pick[..., None, None], axis=-2)[..., 0, :]
    q = q / jnp.linalg.norm(q, axis=-1, keepdims=True)
    return q * jnp.where(q[..., :1] < 0, -1.0, 1.0)


def np_geodesic_deg(r_a: np.ndarray, r_b: np.ndarray) -> np.ndarray:
    """Angle between rotations in degrees, numpy float64, (...)."""
    m = np.swapaxes(np.asarray(r_a, np.float64), -1, -2) @ np.asarray(r_b, np.float64)
    v = 0.5 * np.stack(
        [m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0], m[..., 1, 0] - m[..., 0, 1]], -1
    )
    c = 0.5 * (np.trace(m, axis1=-2, axis2=-1) - 1.0)
    return np.degrees(np.arctan2(np.linalg.norm(v, axis=-1), c))


def np_log(r: np.ndarray) -> np.ndarray:
    """Rotation vectors of rotations (..., 3, 3), numpy float64, (..., 3)."""
    r = np.asarray(r, np.float64)
    v = 0.5 * np.stack(
        [r[..., 2, 1] - r[..., 1, 2], r[..., 0, 2] - r[..., 2, 0], r[..., 1, 0] - r[..., 0, 1]], -1
    )
    s = np.linalg.norm(v, axis=-1)
    c = 0.5 * (np.trace(r, axis1=-2, axis2=-1) - 1.0)
    theta = np.arctan2(s, c)
    scale = np.where(s < 1e-9, 1.0, theta / np.maximum(s, 1e-12))
    return scale[..., None] * v


def np_project_so3(m: np.ndarray) -> np.ndarray:
    """The rotation nearest (Frobenius) to each (..., 3, 3) matrix (SVD, det fixed to +1)."""
    u, _, vt = np.linalg.svd(np.asarray(m, np.float64))
    d = np.sign(np.linalg.det(u @ vt))
    u = u.copy()
    u[..., :, -1] *= d[..., None]
    return u @ vt


def np_axis_angle(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Rotations of unit axes (..., 3) by angles (...), radians, numpy, (..., 3, 3)."""
    axis = np.asarray(axis, np.float64)
    axis = axis / np.linalg.norm(axis, axis=-1, keepdims=True)
    angle = np.asarray(angle, np.float64)[..., None, None]
    x, y, z = axis[..., 0], axis[..., 1], axis[..., 2]
    o = np.zeros_like(x)
    k = np.stack([np.stack([o, -z, y], -1), np.stack([z, o, -x], -1), np.stack([-y, x, o], -1)], -2)
    return np.eye(3) + np.sin(angle) * k + (1.0 - np.cos(angle)) * (k @ k)
