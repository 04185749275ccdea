import numpy as np
import pytest
import scipy.stats

from jaxiil.analysis.probes import fit_probe, probe_records
from jaxiil.analysis.synthetic import synthetic_records
from jaxiil.errors import InputError


def _latents(rng, n_episodes, n_steps, dim, separation):
    """Per episode: the first half pre (label 0), the second post, shifted by `separation` on a
    random unit direction, on top of unit Gaussian noise."""
    u = rng.normal(size=dim)
    u /= np.linalg.norm(u)
    y = np.tile((np.arange(n_steps) >= n_steps // 2).astype(int), n_episodes)
    x = rng.normal(size=(n_episodes * n_steps, dim)) + separation * y[:, None] * u
    groups = np.repeat(np.arange(n_episodes), n_steps)
    return x, y, groups, u


def test_separable_latents_are_decoded():
    rng = np.random.default_rng(0)
    x, y, g, u = _latents(rng, 40, 30, 16, separation=8.0)
    result = fit_probe(x, y, g, seed=0)
    # the Bayes accuracy is Φ(4) = 0.99997
    assert result.accuracy > 0.99
    assert result.auc > 0.999
    # with separable classes the boundary is only pinned down up to the margin, so loosely
    assert abs(result.direction @ u) > 0.9
    assert set(result.train_groups).isdisjoint(result.test_groups)


def test_partly_separable_latents_reach_bayes_accuracy():
    rng = np.random.default_rng(1)
    x, y, g, u = _latents(rng, 60, 40, 8, separation=2.0)
    result = fit_probe(x, y, g, seed=1)
    bayes = scipy.stats.norm.cdf(1.0)  # half the separation, in noise units
    assert result.accuracy == pytest.approx(bayes, abs=0.03)
    assert result.direction @ u > 0.97


def test_inseparable_latents_give_chance():
    rng = np.random.default_rng(2)
    x, y, g, _ = _latents(rng, 60, 40, 8, separation=0.0)
    result = fit_probe(x, y, g, seed=2)
    assert result.accuracy == pytest.approx(0.5, abs=0.05)
    assert result.auc == pytest.approx(0.5, abs=0.05)


def test_split_is_by_episode_so_memorised_episodes_do_not_score():
    # every episode has its own latent offset and a label fixed for the whole episode: a probe
    # can only memorise episode identity, which held-out episodes cannot reward
    rng = np.random.default_rng(3)
    n_ep, n_steps, dim = 60, 20, 40
    offsets = rng.normal(0, 3, (n_ep, dim))
    labels = rng.integers(0, 2, n_ep)
    x = np.repeat(offsets, n_steps, axis=0) + 0.1 * rng.normal(size=(n_ep * n_steps, dim))
    y = np.repeat(labels, n_steps)
    g = np.repeat(np.arange(n_ep), n_steps)
    assert fit_probe(x, y, g, seed=0).auc < 0.75


def test_projection_is_signed_distance():
    rng = np.random.default_rng(4)
    x, y, g, _ = _latents(rng, 20, 20, 4, separation=6.0)
    r = fit_probe(x, y, g)
    proj = r.project(x)
    assert np.mean(proj[y == 1] > 0) > 0.95 and np.mean(proj[y == 0] < 0) > 0.95
    assert np.linalg.norm(r.direction) == pytest.approx(1.0)


def test_probe_on_records_recovers_planted_direction():
    records, truth = synthetic_records(
        grid=(3, 3), per_cell=3, n_steps=50, latent_separation=6.0, seed=5
    )
    r = probe_records(records, window=10)
    assert r.accuracy > 0.97
    assert abs(r.direction @ truth.latent_direction) > 0.9


def test_no_latents_is_a_clear_error():
    records, _ = synthetic_records(grid=(2, 2), per_cell=2, n_steps=40, latent_dim=0, seed=0)
    with pytest.raises(InputError, match="no latent state"):
        probe_records(records)


def test_subsampling_caps_the_steps_and_keeps_the_answer():
    records, _ = synthetic_records(
        grid=(3, 3), per_cell=3, n_steps=50, latent_separation=6.0, seed=6
    )
    r = probe_records(records, max_samples=300)
    assert r.n_train + r.n_test == 300
    assert r.accuracy > 0.95
