"""Kernel density estimates and the Jensen–Shannon divergence between action distributions.

The paper compares the distribution of each action dimension before and after the first
encounter (Fig. 4B1) by the Jensen–Shannon divergence of their kernel density estimates, and
reports the mean over the four dimensions with a 95% bootstrap interval.

A record set easily holds 10^6 steps, and a bootstrap re-estimates every density a thousand
times, so the densities here are *binned* Gaussian KDEs: samples are counted on a fine grid and
the counts smoothed with a Gaussian filter (`scipy.ndimage.gaussian_filter1d`) whose width is
Scott's bandwidth, the default of `scipy.stats.gaussian_kde`. With bins much narrower than the
bandwidth this agrees with the exact KDE; episode-wise counts then make a bootstrap resample a
single weighted sum.

Divergences are in bits (base 2) by default, so they lie in [0, 1].
"""

from __future__ import annotations

import dataclasses

import numpy as np
import scipy.ndimage
import scipy.spatial.distance
import scipy.stats

from jaxiil.analysis.bootstrap import Interval, bootstrap_ci
from jaxiil.analysis.encounters import pre_post_steps
from jaxiil.analysis.records import EpisodeRecords
from jaxiil.errors import InputError


def js_divergence(p: np.ndarray, q: np.ndarray, base: float = 2.0) -> float:
    """Jensen–Shannon divergence of two densities tabulated on the same uniform grid.

    Args:
      p, q: (G,) non-negative density values on a common uniform grid (any normalisation).
      base: logarithm base (2 gives bits, bounded by 1).

    Returns:
      JS(p, q) = ½ KL(p‖m) + ½ KL(q‖m), m = ½ (p + q).
    """
    p = np.asarray(p, dtype=np.float64)
    q = np.asarray(q, dtype=np.float64)
    if p.shape != q.shape or p.ndim != 1:
        raise InputError(
            f"js_divergence: p and q must be 1-d of one shape, got {p.shape}, {q.shape}"
        )
    if np.any(p < 0) or np.any(q < 0) or p.sum() <= 0 or q.sum() <= 0:
        raise InputError("js_divergence: densities must be non-negative with positive mass")
    # scipy returns the Jensen–Shannon *distance*, the square root of the divergence
    return float(scipy.spatial.distance.jensenshannon(p, q, base=base) ** 2)


def scott_bandwidth(n: float, std: float) -> float:
    """Scott's rule for one dimension, h = σ n^(-1/5), as `scipy.stats.gaussian_kde` uses."""
    return float(std) * float(n) ** (-0.2)


def kde_on_grid(samples: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """Exact Gaussian KDE (`scipy.stats.gaussian_kde`, Scott's bandwidth) of 1-d samples.

    Args:
      samples: (N,) values, N ≥ 2 and not all equal.
      grid: (G,) points to evaluate at.

    Returns:
      (G,) density values.
    """
    samples = np.asarray(samples, dtype=np.float64).ravel()
    if samples.size < 2 or np.ptp(samples) == 0:
        raise InputError("kde: need at least two distinct samples")
    return scipy.stats.gaussian_kde(samples)(np.asarray(grid, dtype=np.float64))


@dataclasses.dataclass(frozen=True)
class BinnedSamples:
    """Per-unit histograms of D-dimensional samples on one uniform grid per dimension.

    Attributes:
      counts: (U, D, B) sample counts of each unit (episode) per dimension and bin.
      sums: (U, D) sum of the samples of each unit, for the bandwidth.
      sq_sums: (U, D) sum of squared samples of each unit.
      n: (U,) samples of each unit.
      edges: (D, B + 1) bin edges.
    """

    counts: np.ndarray
    sums: np.ndarray
    sq_sums: np.ndarray
    n: np.ndarray
    edges: np.ndarray

    @property
    def centers(self) -> np.ndarray:
        """(D, B) bin centres."""
        return 0.5 * (self.edges[:, 1:] + self.edges[:, :-1])


def bin_samples(
    values: np.ndarray, unit: np.ndarray, n_units: int, edges: np.ndarray
) -> BinnedSamples:
    """Histogram samples per unit.

    Args:
      values: (N, D) samples.
      unit: (N,) int unit (episode) index of each sample, in [0, n_units).
      n_units: U.
      edges: (D, B + 1) uniform bin edges per dimension; samples outside are clipped to the end
        bins (they are actions already clipped to [-1, 1] in practice).

    Returns:
      The `BinnedSamples`.
    """
    values = np.asarray(values, dtype=np.float64)
    n_dim = values.shape[1]
    n_bins = edges.shape[1] - 1
    counts = np.zeros((n_units, n_dim, n_bins))
    for d in range(n_dim):
        lo, hi = edges[d, 0], edges[d, -1]
        b = np.clip(((values[:, d] - lo) / (hi - lo) * n_bins).astype(np.int64), 0, n_bins - 1)
        np.add.at(counts, (unit, d, b), 1.0)
    sums = np.zeros((n_units, n_dim))
    sq = np.zeros((n_units, n_dim))
    np.add.at(sums, unit, values)
    np.add.at(sq, unit, values**2)
    n = np.bincount(unit, minlength=n_units).astype(np.float64)
    return BinnedSamples(counts=counts, sums=sums, sq_sums=sq, n=n, edges=np.asarray(edges))


def binned_kde(binned: BinnedSamples, weights: np.ndarray | None = None) -> np.ndarray:
    """Binned Gaussian KDE of the (weighted) union of units, per dimension.

    Args:
      binned: per-unit histograms.
      weights: (U,) how many times each unit is counted (a bootstrap resample); all ones if None.

    Returns:
      (D, B) densities on `binned.centers`, each integrating to one over the grid.
    """
    w = np.ones(binned.n.shape[0]) if weights is None else np.asarray(weights, dtype=np.float64)
    counts = np.tensordot(w, binned.counts, axes=1)  # (D, B)
    n = float(w @ binned.n)
    if n < 2:
        raise InputError("kde: need at least two samples")
    mean = (w @ binned.sums) / n
    var = np.maximum((w @ binned.sq_sums) / n - mean**2, 0.0) * n / (n - 1)
    widths = binned.edges[:, 1] - binned.edges[:, 0]
    out = np.empty_like(counts)
    for d in range(counts.shape[0]):
        # a dimension with (nearly) constant samples has no Scott bandwidth; one bin keeps it a
        # narrow spike instead of a division by zero
        sigma_bins = max(scott_bandwidth(n, np.sqrt(var[d])) / widths[d], 1.0)
        smooth = scipy.ndimage.gaussian_filter1d(counts[d], sigma_bins, mode="constant", truncate=5)
        out[d] = smooth / (smooth.sum() * widths[d])
    return out


def default_edges(
    n_dim: int, support: tuple[float, float] = (-1.0, 1.0), n_bins: int = 400, pad: float = 0.25
) -> np.ndarray:
    """(D, n_bins + 1) uniform edges over `support` widened by `pad` of its width on each side.

    The padding lets the kernel of samples near a bound spread past it instead of being cut
    off (the densities are renormalised over the whole grid).
    """
    lo, hi = support
    width = hi - lo
    e = np.linspace(lo - pad * width, hi + pad * width, n_bins + 1)
    return np.tile(e, (n_dim, 1))


def js_per_dimension(
    pre: BinnedSamples, post: BinnedSamples, weights: np.ndarray | None = None, base: float = 2.0
) -> np.ndarray:
    """(D,) Jensen–Shannon divergence per dimension between two binned sample sets.

    `pre` and `post` must share units (the same episodes) and edges; `weights` resamples units.
    """
    p = binned_kde(pre, weights)
    q = binned_kde(post, weights)
    return np.array([js_divergence(p[d], q[d], base) for d in range(p.shape[0])])


@dataclasses.dataclass(frozen=True)
class ActionDivergence:
    """Pre- versus post-encounter action distributions of a record set.

    Attributes:
      per_dimension: (D,) JS divergence of each action dimension, bits.
      mean: their mean, the paper's headline number.
      interval: episode-bootstrap interval of `mean` (None when not computed).
      grid: (D, B) where the densities are tabulated.
      density_pre, density_post: (D, B) binned KDEs.
      n_pre, n_post: steps on each side.
    """

    per_dimension: np.ndarray
    mean: float
    interval: Interval | None
    grid: np.ndarray
    density_pre: np.ndarray
    density_post: np.ndarray
    n_pre: int
    n_post: int


def action_divergence(
    records: EpisodeRecords,
    *,
    window: int | None = None,
    n_resamples: int = 1000,
    confidence: float = 0.95,
    base: float = 2.0,
    seed: int = 0,
) -> ActionDivergence:
    """JS divergence between pre- and post-encounter actions, per dimension and on average.

    The bootstrap resamples encountered *episodes* (with both of their sides together), since
    steps of an episode are not independent.

    Args:
      records: the episodes.
      window: use only this many steps on each side of the encounter; all if None.
      n_resamples: bootstrap resamples (0 skips the interval).
      confidence: interval coverage.
      base: logarithm base of the divergence.
      seed: bootstrap seed.
    """
    pre, post = pre_post_steps(records, window)
    episodes = np.flatnonzero(pre.any(axis=1) & post.any(axis=1))
    if episodes.size < 2:
        raise InputError(
            "action divergence: need at least 2 episodes with steps before and after an encounter"
        )
    unit_of = np.full(records.n_episodes, -1)
    unit_of[episodes] = np.arange(episodes.size)
    edges = default_edges(records.actions.shape[2])
    sides = []
    for mask in (pre, post):
        mask = mask & (unit_of[:, None] >= 0)
        e, k = np.nonzero(mask)
        sides.append(bin_samples(records.actions[e, k], unit_of[e], episodes.size, edges))
    binned_pre, binned_post = sides
    per_dim = js_per_dimension(binned_pre, binned_post, base=base)
    interval = None
    if n_resamples > 0:

        def statistic(idx: np.ndarray) -> float:
            weights = np.bincount(idx, minlength=episodes.size).astype(np.float64)
            return float(np.mean(js_per_dimension(binned_pre, binned_post, weights, base)))

        interval = bootstrap_ci(
            statistic, episodes.size, n_resamples=n_resamples, confidence=confidence, seed=seed
        )
    return ActionDivergence(
        per_dimension=per_dim,
        mean=float(per_dim.mean()),
        interval=interval,
        grid=binned_pre.centers,
        density_pre=binned_kde(binned_pre),
        density_post=binned_kde(binned_post),
        n_pre=int(binned_pre.n.sum()),
        n_post=int(binned_post.n.sum()),
    )
