import dataclasses

import numpy as np
import pytest
from sklearn.datasets import make_blobs
from sklearn.metrics import adjusted_rand_score

from jaxiil.analysis.modes import choose_k, mode_features, wrapping_modes
from jaxiil.analysis.synthetic import synthetic_records
from jaxiil.errors import InputError


def test_kmeans_recovers_planted_blobs():
    z, truth = make_blobs(n_samples=150, centers=4, n_features=5, cluster_std=0.6, random_state=0)
    k, scores, labels = choose_k(z, (2, 7))
    assert k == 4
    assert adjusted_rand_score(truth, labels[k]) > 0.95
    assert scores[4] == max(scores.values())


@pytest.mark.parametrize("seed, n_elem", [(0, 10), (1, 20)])
def test_modes_recover_planted_wrapping_modes(seed, n_elem):
    records, truth = synthetic_records(
        grid=(4, 4), per_cell=4, p_encounter=1.0, p_wrap=1.0, n_elem=n_elem, seed=seed
    )
    result = wrapping_modes(records, window=25, k_range=(2, 7))
    assert result.k == 5
    assert adjusted_rand_score(truth.modes[result.episodes], result.labels) > 0.9
    assert np.all(np.diff(result.count) <= 0), "modes are numbered by decreasing size"
    # the clustering never saw the wrap direction, yet each recovered mode has one
    assert sorted(result.direction) == ["ccw", "ccw", "ccw", "cw", "cw"]


def test_features_ignore_task_variables(small_set):
    records, _ = small_set
    base, _ = mode_features(records, window=20)
    changed = dataclasses.replace(
        records,
        wrap_angle=np.zeros_like(records.wrap_angle),
        success=np.zeros_like(records.success),
        wrapped=np.zeros_like(records.wrapped),
        object_xy=records.object_xy + 0.01,
        coverage=np.zeros_like(records.coverage),
    )
    again, _ = mode_features(changed, window=20)
    np.testing.assert_array_equal(base, again)


def test_features_are_invariant_to_workspace_translation_and_heading(small_set):
    records, _ = small_set
    base, _ = mode_features(records, window=20)
    c, s = np.cos(0.7), np.sin(0.7)
    rot = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    moved = dataclasses.replace(
        records, positions=records.positions @ rot.T + np.array([0.05, -0.02, 0])
    )
    again, _ = mode_features(moved, window=20)
    np.testing.assert_allclose(base, again, atol=1e-4)


def test_mode_success_rates_are_per_mode(small_set):
    records, _ = small_set
    result = wrapping_modes(records, window=20, k_range=(2, 6))
    for m in range(result.k):
        ep = result.episodes[result.labels == m]
        assert result.success_rate[m] == pytest.approx(records.success[ep].mean())
        assert result.representative[m] in ep


def test_bad_k_range(small_set):
    records, _ = small_set
    with pytest.raises(InputError, match="k_min"):
        wrapping_modes(records, window=20, k_range=(1, 3))


def test_feature_families_cover_every_column(small_set):
    from jaxiil.analysis.modes import feature_families

    records, _ = small_set
    features, _ = mode_features(records, window=20, n_times=4)
    families = feature_families(records.n_elem, 4)
    assert families.shape == (features.shape[1],)
    assert np.bincount(families).tolist() == [
        4 * records.n_elem,
        4 * (records.n_elem - 1),
        4 * (records.n_elem - 1),
        4 * records.n_elem,
    ]
