import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.linalg import expm
from scipy.spatial.transform import Rotation

from jaxiil.rod import math as rm


def skew(v):
    return np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])


@pytest.mark.parametrize("scale", [1e-6, 1e-2, 0.09, 0.11, 1.0, 3.0])
def test_rotation_matrix_is_the_matrix_exponential(x64, scale):
    rng = np.random.default_rng(0)
    theta = rng.normal(size=(3, 8))
    theta = scale * theta / np.linalg.norm(theta, axis=0)
    R = np.asarray(rm.rotation_matrix(jnp.asarray(theta)))
    for i in range(8):
        np.testing.assert_allclose(R[:, :, i], expm(skew(theta[:, i])), atol=1e-13)


@pytest.mark.parametrize("angle", [1e-7, 0.05, 0.3, 1.5, 2.8])
def test_relative_rotation_vector_inverts_rotate(x64, angle):
    rng = np.random.default_rng(1)
    q_prev = Rotation.random(16, random_state=2).as_matrix().transpose(1, 2, 0)
    phi = rng.normal(size=(3, 16))
    phi = angle * phi / np.linalg.norm(phi, axis=0)
    q_next = rm.rotate_directors(jnp.asarray(q_prev), jnp.asarray(phi))
    np.testing.assert_allclose(
        np.asarray(rm.relative_rotation_vector(q_next, jnp.asarray(q_prev))), phi, atol=1e-10
    )


def test_frame_rotation_follows_angular_velocity():
    # d1 of a frame spinning about its own d3 at w turns towards d2: d(d1)/dt = w d3 x d1 = w d2
    Q = jnp.eye(3)[:, :, None]
    w = 0.2
    Q1 = rm.rotate_directors(Q, jnp.asarray([[0.0], [0.0], [w]]))
    np.testing.assert_allclose(np.asarray(Q1[0, :, 0]), [np.cos(w), np.sin(w), 0.0], atol=1e-6)


def test_safe_norm_has_finite_gradient_at_zero():
    g = jax.grad(lambda v: rm.safe_norm(v).sum())(jnp.zeros((3, 2)))
    assert np.all(np.isfinite(np.asarray(g)))
    g = jax.grad(
        lambda v: rm.relative_rotation_vector(
            rm.rotate_directors(jnp.eye(3)[:, :, None], v), jnp.eye(3)[:, :, None]
        ).sum()
    )(jnp.zeros((3, 1)))
    assert np.all(np.isfinite(np.asarray(g)))
