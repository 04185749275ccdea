"""The observation mapper: rotation algebra, files, and undoing a planted sensing gap.

`planted_pairs` (also used by the fine-tuning and adaptation tests) makes synthetic paired
trials: `sim` are smooth random orientation trajectories of four sensors; `real` is what sensors
with a known mounting misalignment (a fixed rotation per sensor, R_real = R_sim M_k) and a
one-step latency would report. The truth to recover is known exactly.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxiil.errors import InputError
from jaxiil.reality import mapper as mp


def rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rodrigues' formula: the rotation by `angle` (rad) about `axis`, (3, 3)."""
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    k = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k


def _euler(r: np.ndarray, p: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Rz(y) Ry(p) Rx(r) for arrays of angles (...,) -> (..., 3, 3)."""
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    out = np.empty(r.shape + (3, 3))
    out[..., 0, 0] = cy * cp
    out[..., 0, 1] = cy * sp * sr - sy * cr
    out[..., 0, 2] = cy * sp * cr + sy * sr
    out[..., 1, 0] = sy * cp
    out[..., 1, 1] = sy * sp * sr + cy * cr
    out[..., 1, 2] = sy * sp * cr - cy * sr
    out[..., 2, 0] = -sp
    out[..., 2, 1] = cp * sr
    out[..., 2, 2] = cp * cr
    return out


def planted_pairs(n: int, t: int, seed: int, angle_deg: float = 20.0, delay: int = 1):
    """(real, sim, misalignments): (n, t, 36), (n, t, 36) float32 and (4, 3, 3)."""
    rng = np.random.default_rng(seed)
    steps = np.arange(t)[None, :, None, None]  # (1, t, 1, 1)
    freq = rng.uniform(0.02, 0.08, (n, 1, 4, 3, 2))
    phase = rng.uniform(0, 2 * np.pi, (n, 1, 4, 3, 2))
    amp = rng.uniform(0.2, 0.6, (n, 1, 4, 3, 2))
    angles = (amp * np.sin(2 * np.pi * freq * steps[..., None] + phase)).sum(-1)  # (n,t,4,3)
    sim = _euler(angles[..., 0], angles[..., 1], angles[..., 2])  # (n, t, 4, 3, 3)
    mis_rng = np.random.default_rng(12345)  # the same planted mounting for every seed
    mis = np.stack([rotation(mis_rng.normal(size=3), np.radians(angle_deg)) for _ in range(4)])
    real = sim @ mis
    if delay:
        real = np.concatenate([np.repeat(real[:, :1], delay, axis=1), real[:, :-delay]], axis=1)
    flat = lambda x: x.reshape(n, t, 36).astype(np.float32)  # noqa: E731
    return flat(real), flat(sim), mis


def test_projection_returns_the_nearest_rotation():
    rng = np.random.default_rng(0)
    rots = np.stack([rotation(rng.normal(size=3), rng.uniform(0, np.pi)) for _ in range(8)])
    flat = jnp.asarray(rots.reshape(2, 36), jnp.float32)
    # a rotation is its own projection
    np.testing.assert_allclose(mp.project_rotations(flat), flat, atol=2e-6)
    # scaled and perturbed: the result is orthonormal with det +1 and close to the original
    noisy = flat * 1.3 + 0.05 * jnp.asarray(rng.normal(size=(2, 36)), jnp.float32)
    proj = np.asarray(mp.project_rotations(noisy)).reshape(8, 3, 3)
    np.testing.assert_allclose(
        proj @ np.transpose(proj, (0, 2, 1)), np.broadcast_to(np.eye(3), (8, 3, 3)), atol=1e-5
    )
    np.testing.assert_allclose(np.linalg.det(proj), 1.0, atol=1e-5)
    assert float(mp.geodesic_deg(jnp.asarray(proj.reshape(2, 36)), flat).max()) < 5.0
    # a reflection maps to a rotation (det +1), never to a reflection
    refl = jnp.asarray(np.diag([1.0, 1.0, -1.0]).reshape(9), jnp.float32)
    assert np.linalg.det(np.asarray(mp.project_rotations(refl)).reshape(3, 3)) == pytest.approx(1.0)


def test_geodesic_angle_of_known_rotations():
    for angle in (0.0, 10.0, 90.0, 179.0):
        a = rotation([1.0, 2.0, 3.0], 0.3)
        b = a @ rotation([0.0, 1.0, 1.0], np.radians(angle))
        got = mp.geodesic_deg(jnp.asarray(a.reshape(9)), jnp.asarray(b.reshape(9)))
        assert float(got[0]) == pytest.approx(angle, abs=0.05)


def test_a_fresh_residual_mapper_is_the_identity():
    spec = mp.MapperSpec(36, (8, 4))
    params = mp.init_params(spec, jax.random.key(0))
    real, _, _ = planted_pairs(3, 5, 0)
    obs = jnp.swapaxes(jnp.asarray(real), 0, 1)
    np.testing.assert_allclose(mp.map_sequence(spec, params, obs, project=False), obs, atol=0)


def test_mapper_file_round_trip_and_errors(tmp_path):
    spec = mp.MapperSpec(36, (8, 4), residual=True)
    params = mp.init_params(spec, jax.random.key(1))
    params = jax.tree.map(lambda x: x + 0.01, params)  # the output layer nonzero too
    path = mp.save_mapper(tmp_path / "mapper.npz", spec, params, {"note": "x"})
    spec2, params2, header = mp.load_mapper(path)
    assert spec2 == spec and header["report"] == {"note": "x"}
    for a, b in zip(jax.tree.leaves(params), jax.tree.leaves(params2), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    with pytest.raises(InputError, match="no such file"):
        mp.load_mapper(tmp_path / "nope.npz")
    arrays = dict(np.load(path))
    del arrays["mapper/out/b"]
    np.savez(tmp_path / "broken.npz", **arrays)
    with pytest.raises(InputError, match="mapper/out/b"):
        mp.load_mapper(tmp_path / "broken.npz")
    with pytest.raises(InputError, match="multiple of 9"):
        mp.MapperSpec(10, (4,))


def test_fit_refuses_mismatched_pairs():
    real, sim, _ = planted_pairs(4, 6, 0)
    spec = mp.MapperSpec(36, (4,))
    with pytest.raises(InputError, match="must both be"):
        mp.fit(spec, real, sim[:, :5], jax.random.key(0))
    sim[0, 0, 0] = np.nan
    with pytest.raises(InputError, match="non-finite"):
        mp.fit(spec, real, sim, jax.random.key(0))


@pytest.mark.slow
def test_mapper_undoes_a_planted_misalignment_and_delay():
    # sensors rotated 20 degrees each and one control step late: the held-out error after
    # mapping must fall well below the raw error, and below the error left when only the
    # (known) rotation is undone, which shows the delay is partly undone too
    real, sim, mis = planted_pairs(48, 40, 0)
    spec = mp.MapperSpec(36, (32,))
    cfg = mp.FitConfig(steps=500, batch_size=16, learning_rate=1e-2)
    params, report = mp.fit(spec, real, sim, jax.random.key(0), cfg)
    held, raw = report["heldout"]["geodesic_deg"], report["heldout_unmapped"]["geodesic_deg"]
    unrotated = real.reshape(48, 40, 4, 3, 3) @ np.transpose(mis, (0, 2, 1))
    delay_only = float(
        mp.geodesic_deg(jnp.asarray(unrotated.reshape(48, 40, 36)), jnp.asarray(sim)).mean()
    )
    assert raw > 20.0  # the planted gap is there
    assert held < 0.4 * raw, report
    assert held < 0.75 * delay_only, (held, delay_only)
    assert report["trials"] == {"train": 36, "validation": 0, "heldout": 12}
    assert report["curve"][-1]["train_mse"] < report["curve"][0]["train_mse"]


def test_early_stopping_keeps_the_best_validation_checkpoint():
    real, sim, _ = planted_pairs(12, 10, 1)
    spec = mp.MapperSpec(36, (8,))
    cfg = mp.FitConfig(steps=40, batch_size=4, learning_rate=1e-2, validation_fraction=0.3)
    _, report = mp.fit(spec, real, sim, jax.random.key(0), cfg)
    assert report["trials"] == {"train": 6, "validation": 3, "heldout": 3}
    points = [p for p in report["curve"] if "validation_mse" in p]
    assert len(points) == 20
    best = min(points, key=lambda p: p["validation_mse"])
    # the kept step is the best checkpoint (or 0, the identity, if none beat it)
    assert report["kept_step"] in (best["step"], 0)
