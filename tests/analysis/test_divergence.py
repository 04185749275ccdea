import numpy as np
import pytest
import scipy.integrate
import scipy.stats

from jaxiil.analysis.divergence import (
    bin_samples,
    binned_kde,
    default_edges,
    js_divergence,
    js_per_dimension,
    kde_on_grid,
)


def _js_quadrature(mu1, s1, mu2, s2):
    """JS divergence in bits of two normal densities by adaptive quadrature (independent)."""
    p = scipy.stats.norm(mu1, s1).pdf
    q = scipy.stats.norm(mu2, s2).pdf

    def integrand(x):
        px, qx = p(x), q(x)
        m = 0.5 * (px + qx)
        out = 0.0
        if px > 0:
            out += 0.5 * px * np.log2(px / m)
        if qx > 0:
            out += 0.5 * qx * np.log2(qx / m)
        return out

    lo = min(mu1 - 12 * s1, mu2 - 12 * s2)
    hi = max(mu1 + 12 * s1, mu2 + 12 * s2)
    value, _ = scipy.integrate.quad(integrand, lo, hi, limit=200, points=[mu1, mu2])
    return value


@pytest.mark.parametrize("mu2, s2", [(1.0, 1.0), (0.5, 2.0), (3.0, 0.5)])
def test_js_of_tabulated_gaussians_matches_quadrature(mu2, s2):
    truth = _js_quadrature(0.0, 1.0, mu2, s2)
    grid = np.linspace(-15, 15, 20001)
    got = js_divergence(scipy.stats.norm(0, 1).pdf(grid), scipy.stats.norm(mu2, s2).pdf(grid))
    assert got == pytest.approx(truth, abs=1e-6)


def test_js_bounds():
    grid = np.linspace(-5, 5, 1001)
    p = scipy.stats.norm(0, 1).pdf(grid)
    assert js_divergence(p, p) == pytest.approx(0.0, abs=1e-12)
    far = scipy.stats.norm(100, 1).pdf(np.linspace(95, 105, 1001))
    # disjoint supports on one grid: concatenate the two grids so both live on it
    assert js_divergence(
        np.concatenate([p, 0 * far]), np.concatenate([0 * p, far])
    ) == pytest.approx(1.0)


def test_binned_kde_of_gaussian_samples_matches_quadrature():
    rng = np.random.default_rng(0)
    n = 20000
    a = rng.normal(0.0, 0.2, n)
    b = rng.normal(0.3, 0.25, n)
    truth = _js_quadrature(0.0, 0.2, 0.3, 0.25)
    edges = default_edges(1, (-1.5, 1.5), n_bins=600)
    pre = bin_samples(a[:, None], np.zeros(n, int), 1, edges)
    post = bin_samples(b[:, None], np.zeros(n, int), 1, edges)
    got = js_per_dimension(pre, post)[0]
    # the KDE smooths both densities a little (Scott: h ≈ 0.14 σ here), lowering JS slightly
    assert got == pytest.approx(truth, rel=0.05)


def test_binned_kde_agrees_with_scipy_gaussian_kde():
    rng = np.random.default_rng(1)
    x = np.concatenate([rng.normal(-0.4, 0.1, 3000), rng.normal(0.5, 0.2, 2000)])
    edges = default_edges(1, (-1, 1), n_bins=800)
    binned = bin_samples(x[:, None], np.zeros(x.size, int), 1, edges)
    dens = binned_kde(binned)[0]
    exact = kde_on_grid(x, binned.centers[0])
    assert np.max(np.abs(dens - exact)) < 0.02 * exact.max()


def test_resampling_weights_equal_duplicated_units():
    rng = np.random.default_rng(2)
    x = rng.normal(size=(300, 2))
    unit = np.repeat(np.arange(3), 100)
    edges = default_edges(2, (-4, 4), n_bins=200)
    weights = np.array([2.0, 0.0, 1.0])
    weighted = binned_kde(bin_samples(x, unit, 3, edges), weights)
    dup = np.concatenate([x[unit == 0], x[unit == 0], x[unit == 2]])
    direct = binned_kde(bin_samples(dup, np.zeros(len(dup), int), 1, edges))
    np.testing.assert_allclose(weighted, direct, atol=1e-10)


def test_saturated_actions_are_disjoint_spikes():
    # a saturated tendon sits at exactly +1 before and -1 after: no Scott bandwidth exists
    # (zero variance), yet the divergence must be the maximum, one bit
    n = 500
    edges = default_edges(1)
    pre = bin_samples(np.ones((n, 1)), np.zeros(n, int), 1, edges)
    post = bin_samples(-np.ones((n, 1)), np.zeros(n, int), 1, edges)
    assert js_per_dimension(pre, post)[0] == pytest.approx(1.0, abs=1e-9)
    assert np.all(np.isfinite(binned_kde(pre)))
