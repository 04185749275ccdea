"""The Madgwick filter against exact orientations of synthetic motions."""

import numpy as np
import pytest

from jaxiil.deploy.madgwick import (
    Madgwick,
    orientation_from_gravity,
    quat_to_matrix,
    rotation_angle,
)

G = 9.81
DT = 1.0 / 38.0  # the paper's IMU rate
DEG = np.pi / 180


def _rodrigues(rotvec):
    """exp(skew(rotvec)) by Rodrigues' formula: an independent reference for the quaternions."""
    angle = np.linalg.norm(rotvec)
    k = rotvec / angle
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(angle) * kx + (1 - np.cos(angle)) * kx @ kx


def _tilted(roll, pitch, yaw=0.0):
    return (
        _rodrigues(np.array([0, 0, yaw + 1e-12]))
        @ _rodrigues(np.array([0, pitch + 1e-12, 0]))
        @ _rodrigues(np.array([roll + 1e-12, 0, 0]))
    )


def _accel(r_true):
    return r_true.T @ np.array([0.0, 0.0, G])


def test_gravity_alignment_is_exact():
    for r_true in (_tilted(0.3, -0.5), _tilted(-2.0, 0.1), _tilted(np.pi, 0.0)):
        q = orientation_from_gravity(_accel(r_true) * 1.3)  # scale must not matter
        up_sensor = quat_to_matrix(q).T @ np.array([0, 0, 1.0])
        np.testing.assert_allclose(up_sensor, _accel(r_true) / G, atol=1e-12)


def test_converges_to_a_static_tilt_from_identity():
    r_true = _tilted(0.6, -0.4)
    f = Madgwick(beta=0.1)
    for _ in range(int(60 / DT)):
        f.update(np.zeros(3), _accel(r_true), DT)
    # without a magnetometer only the tilt (the direction of gravity) is observable
    up_est = f.matrix.T @ [0, 0, 1.0]
    up_true = r_true.T @ [0, 0, 1.0]
    err = np.arccos(np.clip(up_est @ up_true, -1, 1))
    assert err < 0.2 * DEG, f"tilt error {err / DEG:.3f} deg"


@pytest.mark.parametrize("beta", [0.0, 0.05, 0.2])
def test_tracks_a_constant_rate_rotation_exactly(beta):
    """R(t) = R0 expm([w]x t) for a body rate w; the filter must follow it to 0.01 deg."""
    r0 = _tilted(0.3, 0.2, 0.5)
    w = np.array([0.4, -0.7, 1.1])  # rad/s, sensor frame
    f = Madgwick(q0=_quat_of(r0), beta=beta)
    worst = 0.0
    for k in range(1, int(20 / DT) + 1):
        r_true = r0 @ _rodrigues(w * k * DT)
        f.update(w, _accel(r_true), DT)
        worst = max(worst, rotation_angle(f.matrix, r_true))
    assert worst < 0.01 * DEG, f"worst error {worst / DEG:.4f} deg"


def test_noisy_varying_motion_stays_within_two_degrees():
    """Piecewise-constant body rates (exact truth), noisy gyro and accelerometer, tilt error."""
    rng = np.random.default_rng(0)
    r_true = _tilted(0.1, -0.2)
    f = Madgwick(q0=_quat_of(r_true), beta=0.05)
    worst_tilt = 0.0
    for k in range(int(30 / DT)):
        t = k * DT
        w = np.array([0.8 * np.sin(0.7 * t), 0.6 * np.cos(0.4 * t), 0.3 * np.sin(0.2 * t)])
        r_true = r_true @ _rodrigues(w * DT + 1e-12)
        gyro = w + rng.normal(0, 0.01, 3)
        accel = _accel(r_true) + rng.normal(0, 0.05, 3)
        f.update(gyro, accel, DT)
        up_est, up_true = f.matrix.T @ [0, 0, 1.0], r_true.T @ [0, 0, 1.0]
        worst_tilt = max(worst_tilt, np.arccos(np.clip(up_est @ up_true, -1, 1)))
    assert worst_tilt < 2 * DEG, f"worst tilt error {worst_tilt / DEG:.2f} deg"
    assert rotation_angle(f.matrix, r_true) < 3 * DEG  # yaw drifts only by the gyro noise


def test_output_is_a_rotation_matrix():
    f = Madgwick(beta=0.1)
    for _ in range(100):
        r = f.update(np.array([2.0, -1.0, 3.0]), np.array([1.0, 2.0, 9.0]), DT)
    m = quat_to_matrix(r)
    np.testing.assert_allclose(m @ m.T, np.eye(3), atol=1e-12)
    assert abs(np.linalg.det(m) - 1) < 1e-12


def _quat_of(r):
    """Quaternion of a rotation matrix (Shepperd's method on the largest diagonal term)."""
    tr = np.trace(r)
    if tr > 0:
        s = 2 * np.sqrt(1 + tr)
        q = [0.25 * s, (r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s]
    else:
        i = int(np.argmax(np.diag(r)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2 * np.sqrt(1 + r[i, i] - r[j, j] - r[k, k])
        q = np.zeros(4)
        q[0] = (r[k, j] - r[j, k]) / s
        q[1 + i] = 0.25 * s
        q[1 + j] = (r[j, i] + r[i, j]) / s
        q[1 + k] = (r[k, i] + r[i, k]) / s
    q = np.asarray(q)
    np.testing.assert_allclose(quat_to_matrix(q), r, atol=1e-9)  # the helper itself is right
    return q


def test_recovers_from_a_tilt_error_while_rotating():
    """Start 20 deg off in tilt during a constant-rate rotation: gravity pulls the tilt back."""
    r0 = _tilted(0.3, 0.2, 0.5)
    w = np.array([0.2, -0.3, 0.9])
    f = Madgwick(q0=_quat_of(r0 @ _tilted(20 * DEG, 0.0)), beta=0.1)
    for k in range(1, int(30 / DT) + 1):
        r_true = r0 @ _rodrigues(w * k * DT)
        f.update(w, _accel(r_true), DT)
    up_est, up_true = f.matrix.T @ [0, 0, 1.0], r_true.T @ [0, 0, 1.0]
    err = np.arccos(np.clip(up_est @ up_true, -1, 1))
    assert err < 0.5 * DEG, f"tilt error after 30 s: {err / DEG:.3f} deg"
