import numpy as np
import pytest

from jaxiil.analysis.bootstrap import bootstrap_ci
from jaxiil.errors import InputError


def _clustered(rng, n_episodes, n_steps, mu):
    """Steps sharing a per-episode offset: the steps of one episode are strongly correlated."""
    offsets = rng.normal(0.0, 1.0, (n_episodes, 1))
    return mu + offsets + rng.normal(0.0, 0.5, (n_episodes, n_steps))


def _coverage(by_episode: bool, n_rep=300, n_episodes=40, n_steps=20, mu=2.0):
    rng = np.random.default_rng(7)
    hits = 0
    for rep in range(n_rep):
        x = _clustered(rng, n_episodes, n_steps, mu)
        if by_episode:
            means = x.mean(axis=1)
            ci = bootstrap_ci(
                lambda i, m=means: m[i].mean(axis=-1),
                n_episodes,
                n_resamples=400,
                vectorized=True,
                seed=rep,
            )
        else:
            flat = x.ravel()
            ci = bootstrap_ci(
                lambda i, f=flat: f[i].mean(axis=-1),
                flat.size,
                n_resamples=400,
                vectorized=True,
                seed=rep,
            )
        hits += ci.low <= mu <= ci.high
    return hits / n_rep


def test_episode_bootstrap_covers_truth_at_nominal_rate():
    # 300 replications: the binomial standard error at 0.95 is 0.013; the percentile interval
    # of a mean of 40 units runs a little under nominal, so the window is 0.89 .. 0.99
    assert 0.89 <= _coverage(by_episode=True) <= 0.99


def test_step_bootstrap_undercovers_correlated_steps():
    # the same data resampled by step: this is why every interval resamples episodes
    assert _coverage(by_episode=False, n_rep=60) < 0.6


def test_estimate_and_interval_order():
    x = np.random.default_rng(0).normal(size=50)
    ci = bootstrap_ci(lambda i: float(np.median(x[i])), 50, n_resamples=200)
    assert ci.estimate == pytest.approx(np.median(x))
    assert ci.low < ci.estimate < ci.high
    assert ci.as_dict()["n_units"] == 50


def test_bad_arguments():
    with pytest.raises(InputError, match="at least 2"):
        bootstrap_ci(lambda i: 0.0, 1)
    with pytest.raises(InputError, match="confidence"):
        bootstrap_ci(lambda i: 0.0, 5, confidence=1.5)
