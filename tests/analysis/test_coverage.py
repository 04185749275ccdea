import numpy as np
import pytest

from jaxiil.analysis.coverage import cell_index, coverage_curve, coverage_rate
from jaxiil.analysis.synthetic import exploration_path, synthetic_records

WS = (-0.25, 0.25, -0.25, 0.25)


def test_cell_index_edges_and_outside():
    xy = np.array([[-0.25, -0.25], [0.25, 0.25], [0.0, 0.0], [0.3, 0.0], [np.nan, 0.0]])
    np.testing.assert_array_equal(cell_index(xy, WS, (10, 10)), [0, 99, 55, -1, -1])


def test_raster_scan_covers_everything_and_a_dwell_one_cell():
    rng = np.random.default_rng(0)
    raster = exploration_path("raster", 2000, WS, rng)[None]
    assert coverage_curve(raster, np.ones((1, 2000), bool), WS, (8, 8))[0, -1] == pytest.approx(1.0)
    still = np.zeros((1, 50, 2))
    assert coverage_curve(still, np.ones((1, 50), bool), WS, (8, 8))[0, -1] == pytest.approx(1 / 64)


def test_curve_counts_first_visits_and_ignores_padding():
    xy = np.array([[[-0.2, -0.2], [-0.2, -0.2], [0.2, 0.2], [0.0, 0.0]]])
    valid = np.array([[True, True, True, False]])
    curve = coverage_curve(xy, valid, WS, (2, 2))
    np.testing.assert_allclose(curve[0], [0.25, 0.25, 0.5, 0.5])


def test_policies_rank_as_designed():
    rates = {}
    for kind in ("raster", "sweep", "confined"):
        records, _ = synthetic_records(
            grid=(2, 2),
            per_cell=2,
            n_steps=120,
            p_encounter=0.0,
            exploration=kind,
            ragged=False,
            seed=1,
        )
        rates[kind] = coverage_rate(records, (10, 10)).mean()
    assert rates["raster"] > rates["sweep"] > rates["confined"]
    assert rates["confined"] < 0.1
