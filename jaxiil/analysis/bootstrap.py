"""Bootstrap confidence intervals that resample whole episodes.

Steps inside an episode are strongly correlated (the same arm, the same object, a recurrent
policy), so resampling steps would make intervals far too narrow. Every interval here resamples
*episodes* with replacement: the statistic is a function of a vector of episode indices.
The resampling itself is `scipy.stats.bootstrap`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np
import scipy.stats

from jaxiil.errors import InputError


@dataclasses.dataclass(frozen=True)
class Interval:
    """A point estimate with its bootstrap confidence interval.

    Attributes:
      estimate: the statistic on all units.
      low, high: the interval's ends.
      confidence: its nominal coverage, e.g. 0.95.
      n_resamples: bootstrap resamples drawn.
      n_units: episodes (units) resampled.
      method: scipy's interval method ("percentile", "basic" or "BCa").
    """

    estimate: float
    low: float
    high: float
    confidence: float
    n_resamples: int
    n_units: int
    method: str

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


def bootstrap_ci(
    statistic: Callable[[np.ndarray], float | np.ndarray],
    n_units: int,
    *,
    n_resamples: int = 1000,
    confidence: float = 0.95,
    method: str = "percentile",
    vectorized: bool = False,
    seed: int | np.random.Generator | None = 0,
) -> Interval:
    """Confidence interval of `statistic` by resampling its units (episodes) with replacement.

    Args:
      statistic: maps an int array of unit indices, shape (n_units,), to a scalar; with
        `vectorized=True` it maps (..., n_units) to (...) along the last axis.
      n_units: number of units (episodes), at least 2.
      n_resamples: bootstrap resamples.
      confidence: nominal coverage in (0, 1).
      method: "percentile" (the default: it needs no jackknife, so an expensive statistic is
        evaluated only `n_resamples` times), "basic" or "BCa".
      vectorized: whether `statistic` takes a batch of index vectors.
      seed: seed or generator for the resampling.

    Returns:
      The `Interval`, with `estimate` the statistic on all units.
    """
    if n_units < 2:
        raise InputError(f"bootstrap: need at least 2 episodes to resample, got {n_units}")
    if not 0.0 < confidence < 1.0:
        raise InputError(f"bootstrap: confidence must be in (0, 1), got {confidence}")
    if n_resamples < 1:
        raise InputError(f"bootstrap: n_resamples must be positive, got {n_resamples}")
    index = np.arange(n_units)
    estimate = float(statistic(index))
    if vectorized:

        def stat(idx, axis=-1):
            return statistic(np.moveaxis(idx, axis, -1))

    else:
        stat = statistic
    result = scipy.stats.bootstrap(
        (index,),
        stat,
        n_resamples=n_resamples,
        confidence_level=confidence,
        method=method,
        vectorized=vectorized,
        rng=np.random.default_rng(seed) if not isinstance(seed, np.random.Generator) else seed,
    )
    ci = result.confidence_interval
    return Interval(
        estimate=estimate,
        low=float(ci.low),
        high=float(ci.high),
        confidence=float(confidence),
        n_resamples=int(n_resamples),
        n_units=int(n_units),
        method=method,
    )
