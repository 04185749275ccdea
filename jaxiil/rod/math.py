"""Small-vector algebra for the rod, written component by component.

Layout (the whole rod package): vectors are arrays of shape (3, *rest) and matrices (3, 3,
*rest), the component axes first, then the element (or node) axis, then any batch axes. Every
operation here is elementwise over `rest`, so one kernel serves a single rod (3, n) and a
batch of rods (3, n, B) alike, and XLA sees only elementwise fusions over contiguous batch-minor
memory. This measured several times faster on CPU than a per-rod (n, 3) kernel under `vmap`,
whose 3x3 products become tiny dot-generals (see benchmarks/rod_throughput.py).

Directors: `Q[a, b]` is component b (world frame) of director d_a, so the rows of Q are d1, d2,
d3 and `Q @ v_world` gives material-frame components.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp

# Rotations use Taylor polynomials (no sin, cos, atan2 or sqrt) when every angle in the
# array is small enough for them to be exact to round-off, chosen with one `lax.cond` on the
# largest angle: on the batch-minor layout that is a real branch, so the transcendental path
# costs nothing in the usual case (per-substep rotations are ~1e-3 rad, neighbouring
# elements of a tightly wrapped arm ~0.4 rad). Under `vmap` the cond becomes a select and
# both paths run, which is still correct.
_EXP_POLY_MAX_SQ = 0.25  # t^2 below this: the 7-term series err < 1e-15 (t^14 / 14!)
_LOG_POLY_MAX_SQ = {4: 0.25, 8: 0.01}  # sin^2 t below this: 10-term asin(s)/s err < 2e-8 / 1e-20


def dot(a: jax.Array, b: jax.Array) -> jax.Array:
    """Dot product over the component axis: (3, *r), (3, *r) -> (*r)."""
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def cross(a: jax.Array, b: jax.Array) -> jax.Array:
    """Cross product over the component axis: (3, *r), (3, *r) -> (3, *r)."""
    return jnp.stack(
        [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
    )


def norm(a: jax.Array) -> jax.Array:
    """Euclidean norm over the component axis: (3, *r) -> (*r)."""
    return jnp.sqrt(dot(a, a))


def safe_norm(a: jax.Array, eps: float = 1e-12) -> jax.Array:
    """Norm with a finite gradient at zero (double-where: the inner where keeps sqrt's
    derivative from seeing 0, the outer one returns the true value 0)."""
    sq = dot(a, a)
    is_zero = sq < eps * eps
    return jnp.where(is_zero, 0.0, jnp.sqrt(jnp.where(is_zero, 1.0, sq)))


def matvec(m: jax.Array, v: jax.Array) -> jax.Array:
    """m @ v per element: (3, 3, *r), (3, *r) -> (3, *r). With m = Q: world -> material."""
    return jnp.stack([m[i, 0] * v[0] + m[i, 1] * v[1] + m[i, 2] * v[2] for i in range(3)])


def matTvec(m: jax.Array, v: jax.Array) -> jax.Array:
    """m^T @ v per element: (3, 3, *r), (3, *r) -> (3, *r). With m = Q: material -> world."""
    return jnp.stack([m[0, i] * v[0] + m[1, i] * v[1] + m[2, i] * v[2] for i in range(3)])


def matmul(a: jax.Array, b: jax.Array) -> jax.Array:
    """a @ b per element: (3, 3, *r), (3, 3, *r) -> (3, 3, *r)."""
    return jnp.stack(
        [
            jnp.stack([a[i, 0] * b[0, j] + a[i, 1] * b[1, j] + a[i, 2] * b[2, j] for j in range(3)])
            for i in range(3)
        ]
    )


def transpose(m: jax.Array) -> jax.Array:
    """Swap the two component axes: (3, 3, *r) -> (3, 3, *r)."""
    return jnp.swapaxes(m, 0, 1)


def _series(x: jax.Array, coefficients) -> jax.Array:
    """sum_k c_k x^k by Horner's rule."""
    out = jnp.full_like(x, coefficients[-1])
    for c in coefficients[-2::-1]:
        out = out * x + c
    return out


_COS = [(-1.0) ** k / math.factorial(2 * k) for k in range(8)]
_SINC = [(-1.0) ** k / math.factorial(2 * k + 1) for k in range(8)]
_COSC = [(-1.0) ** k / math.factorial(2 * k + 2) for k in range(8)]
_ASINC = [math.factorial(2 * k) / (4**k * math.factorial(k) ** 2 * (2 * k + 1)) for k in range(11)]


def _exp_coefficients(theta_sq: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
    """cos(t), sin(t)/t and (1 - cos t)/t^2 as functions of t^2, safe at t = 0."""

    def series(t2):
        return _series(t2, _COS), _series(t2, _SINC), _series(t2, _COSC)

    def exact(t2):
        small = t2 < _EXP_POLY_MAX_SQ
        # the inner where keeps the exact branch's division away from t = 0 (NaN gradients)
        t2_safe = jnp.where(small, 1.0, t2)
        t = jnp.sqrt(t2_safe)
        c = jnp.cos(t)
        poly = series(t2)
        return (
            jnp.where(small, poly[0], c),
            jnp.where(small, poly[1], jnp.sin(t) / t),
            jnp.where(small, poly[2], (1.0 - c) / t2_safe),
        )

    return jax.lax.cond(jnp.max(theta_sq) < _EXP_POLY_MAX_SQ, series, exact, theta_sq)


def rotation_matrix(theta: jax.Array) -> jax.Array:
    """Rotation matrix exp([theta]x) of a rotation vector (Rodrigues): (3, *r) -> (3, 3, *r).

    R = cos t I + (sin t / t) [theta]x + ((1 - cos t) / t^2) theta theta^T, t = |theta|.
    """
    c, s, k = _exp_coefficients(dot(theta, theta))
    x, y, z = theta[0], theta[1], theta[2]
    return jnp.stack(
        [
            jnp.stack([c + k * x * x, k * x * y - s * z, k * x * z + s * y]),
            jnp.stack([k * y * x + s * z, c + k * y * y, k * y * z - s * x]),
            jnp.stack([k * z * x - s * y, k * z * y + s * x, c + k * z * z]),
        ]
    )


def rotate_directors(Q: jax.Array, theta: jax.Array) -> jax.Array:
    """Directors after turning each frame by the material-frame rotation vector `theta`.

    A frame spinning with material angular velocity w obeys dQ/dt = -[w]x Q, so over a step
    with constant w, Q <- exp(-[w dt]x) Q (the same update as PyElastica's `_rotate`).

    Args:
      Q: directors, (3, 3, *r).
      theta: rotation vectors in the material frame (w dt), (3, *r).
    Returns:
      the rotated directors, (3, 3, *r).
    """
    return matmul(rotation_matrix(-theta), Q)


def relative_rotation_vector(Q_next: jax.Array, Q_prev: jax.Array) -> jax.Array:
    """Rotation vector phi with Q_next = exp(-[phi]x) Q_prev, in the frame of Q_prev.

    This is the discrete curvature's numerator: kappa = phi / rest_voronoi_length
    (Gazzola et al. 2018, eq. 2.9, with the sign convention of rotate_directors). Only the
    trace and the antisymmetric part of R = Q_next Q_prev^T are needed, so nine dot products
    replace the full product.

    Args:
      Q_next, Q_prev: directors, (3, 3, *r).
    Returns:
      phi, (3, *r).
    """

    def entry(a: int, b: int) -> jax.Array:
        return (
            Q_next[a, 0] * Q_prev[b, 0] + Q_next[a, 1] * Q_prev[b, 1] + Q_next[a, 2] * Q_prev[b, 2]
        )

    trace = entry(0, 0) + entry(1, 1) + entry(2, 2)
    # vee(R - R^T) = 2 sin(t) axis of R; phi is minus the rotation vector of R
    vee = jnp.stack(
        [entry(2, 1) - entry(1, 2), entry(0, 2) - entry(2, 0), entry(1, 0) - entry(0, 1)]
    )
    sin_t_sq = 0.25 * dot(vee, vee)
    cos_t = 0.5 * (trace - 1.0)
    limit = _LOG_POLY_MAX_SQ[8 if vee.dtype == jnp.float64 else 4]

    def series(sin_sq, cos):
        # t / sin t = asin(s) / s as a series in s^2, valid for t < pi / 2
        return _series(sin_sq, _ASINC)

    def exact(sin_sq, cos):
        small = (sin_sq < limit) & (cos > 0.0)
        sin_t = jnp.sqrt(jnp.where(small, 1.0, sin_sq))
        # atan2 keeps full accuracy near t = 0 and t = pi, where acos of the trace does not
        t = jnp.arctan2(sin_t, cos)
        ratio = t / jnp.where(sin_t < 1e-30, 1.0, sin_t)
        return jnp.where(small, series(sin_sq, cos), ratio)

    use_series = (jnp.max(sin_t_sq) < limit) & (jnp.min(cos_t) > 0.0)
    ratio = jax.lax.cond(use_series, series, exact, sin_t_sq, cos_t)
    return -0.5 * ratio * vee


def reorthonormalize(Q: jax.Array) -> jax.Array:
    """One Newton-Schulz step towards the nearest rotation: Q <- (3 I - Q Q^T) Q / 2.

    In float32 a rotation by t per substep cannot carry its O(t^2) correction to entries of
    size 1 (eps ~ 6e-8), so directors drift off orthonormality by ~t^2 per substep, steadily.
    One step maps an error e to ~e^2, so calling this once per `advance` keeps them
    orthonormal to round-off. (3, 3, *r) -> (3, 3, *r).
    """
    qqt = matmul(Q, transpose(Q))
    eye = jnp.eye(3, dtype=Q.dtype).reshape((3, 3) + (1,) * (Q.ndim - 2))
    return 0.5 * matmul(3.0 * eye - qqt, Q)


def orthonormality_error(Q: jax.Array) -> jax.Array:
    """max |Q Q^T - I| over the frame's entries: (3, 3, *r) -> (*r)."""
    qqt = matmul(Q, transpose(Q))
    eye = jnp.eye(3, dtype=Q.dtype).reshape((3, 3) + (1,) * (Q.ndim - 2))
    return jnp.max(jnp.abs(qqt - eye), axis=(0, 1))
