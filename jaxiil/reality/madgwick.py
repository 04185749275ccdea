"""A JAX port of the deploy path's Madgwick filter (the IMU, six-axis variant).

The same equations as `jaxiil.deploy.madgwick` (Madgwick, Harrison & Vaidyanathan 2011,
"Estimation of IMU and MARG orientation using a gradient descent algorithm"): an exact
exponential gyro step, then one normalised gradient step of size beta dt towards the measured
"up". Written for jit and vmap (one sensor per call; vmap over sensors and trials) because the
reality model runs it inside the env's step. Its gradient is finite everywhere (double-where
on the norms), because every gradient through the reality model passes through it even when
the filter is off (the selected-away branch still gets a zero cotangent); the diagnosis fits
the filter's biases by Gauss-Newton with a finite-difference Jacobian.
"""

from __future__ import annotations

import jax.numpy as jnp


def quat_mul(p: jnp.ndarray, q: jnp.ndarray) -> jnp.ndarray:
    """Hamilton product p (x) q of (4,) quaternions [w, x, y, z]."""
    pw, px, py, pz = p[0], p[1], p[2], p[3]
    qw, qx, qy, qz = q[0], q[1], q[2], q[3]
    return jnp.stack(
        [
            pw * qw - px * qx - py * qy - pz * qz,
            pw * qx + px * qw + py * qz - pz * qy,
            pw * qy - px * qz + py * qw + pz * qx,
            pw * qz + px * qy - py * qx + pz * qw,
        ]
    )


def quat_exp(rotvec: jnp.ndarray) -> jnp.ndarray:
    """The unit quaternion of a (3,) rotation vector."""
    a2 = jnp.sum(rotvec * rotvec)
    small = a2 < 1e-16
    a = jnp.sqrt(jnp.where(small, 1.0, a2))
    s = jnp.where(small, 0.5, jnp.sin(0.5 * a) / a)
    c = jnp.where(small, 1.0, jnp.cos(0.5 * a))
    return jnp.concatenate([c[None], s * rotvec])


def update(q: jnp.ndarray, gyro: jnp.ndarray, accel: jnp.ndarray, dt, beta) -> jnp.ndarray:
    """One sample: (4,) quaternion (sensor -> world), gyro (3,) rad/s, accel (3,) m/s^2."""
    q = quat_mul(q, quat_exp(gyro * dt))
    # double-where on both norms: the square root's derivative is infinite at zero, and an
    # exactly zero gradient is what an arm at rest gives (the filter starts at the truth), so
    # a guard on the quotient alone would still send NaN into every gradient through the model
    a2 = jnp.sum(accel * accel)
    a_ok = a2 > 1e-18
    a = accel / jnp.sqrt(jnp.where(a_ok, a2, 1.0))
    w, x, y, z = q[0], q[1], q[2], q[3]
    # f(q) = R(q)^T e_z - a: the predicted minus the measured "up" in the sensor frame
    f = jnp.stack(
        [2 * (x * z - w * y) - a[0], 2 * (w * x + y * z) - a[1], 2 * (0.5 - x * x - y * y) - a[2]]
    )
    jac = jnp.stack(
        [
            jnp.stack([-2 * y, 2 * z, -2 * w, 2 * x]),
            jnp.stack([2 * x, 2 * w, 2 * z, 2 * y]),
            jnp.stack([jnp.zeros_like(x), -4 * x, -4 * y, jnp.zeros_like(x)]),
        ]
    )
    grad = jac.T @ f
    g2 = jnp.sum(grad * grad)
    # at the optimum the gradient's direction is undefined: skip the step (as the deploy filter)
    take = (g2 > 1e-24) & a_ok
    g_norm = jnp.sqrt(jnp.where(take, g2, 1.0))
    q = q - jnp.where(take, beta * dt / g_norm, 0.0) * grad
    return q / jnp.sqrt(jnp.sum(q * q))
