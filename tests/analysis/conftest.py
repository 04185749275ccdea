"""Shared fixtures: small synthetic record sets (test data with planted answers)."""

import matplotlib

matplotlib.use("Agg")

import pytest  # noqa: E402

from jaxiil.analysis.synthetic import synthetic_records  # noqa: E402


@pytest.fixture(scope="session")
def small_set():
    """64 episodes over a 4 x 4 placement grid, five planted modes, some failures."""
    return synthetic_records(grid=(4, 4), per_cell=4, seed=3)
