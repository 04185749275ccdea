import numpy as np
import pytest

from jaxiil.analysis.maps import TrialMarks, load_trial_marks, outcome_maps, overall_rates, rate_map
from jaxiil.analysis.synthetic import synthetic_records
from jaxiil.errors import InputError


def test_half_workspace_policy_shows_that_half():
    # a scripted "policy" that wraps only when the object lies left of x = 0
    records, _ = synthetic_records(
        grid=(6, 4),
        per_cell=3,
        n_steps=40,
        p_encounter=1.0,
        p_success=1.0,
        p_wrap=lambda xy: (xy[:, 0] < 0).astype(float),
        seed=0,
    )
    maps = outcome_maps(records, grid=(6, 4))
    assert maps.success.shape == (4, 6)
    np.testing.assert_array_equal(maps.success[:, :3], 1.0)
    np.testing.assert_array_equal(maps.success[:, 3:], 0.0)
    np.testing.assert_array_equal(maps.encounter, 1.0)
    np.testing.assert_array_equal(maps.n_trials, 3)
    assert overall_rates(records)["success"]["rate"] == pytest.approx(0.5)


def test_rate_map_orientation_and_empty_cells():
    ws = (0.0, 2.0, 0.0, 1.0)
    xy = np.array([[0.5, 0.25], [0.5, 0.25], [1.5, 0.75], [2.0, 1.0]])  # the last on the far corner
    rate, count = rate_map(xy, np.array([1, 0, 1, 1], bool), ws, (2, 2))
    assert rate[0, 0] == pytest.approx(0.5)  # row 0 is y_min
    assert rate[1, 1] == pytest.approx(1.0) and count[1, 1] == 2
    assert np.isnan(rate[0, 1]) and np.isnan(rate[1, 0])


def test_conditional_wrap_rate_counts_only_encounters():
    records, _ = synthetic_records(
        grid=(2, 2), per_cell=20, n_steps=40, p_encounter=0.5, p_wrap=1.0, seed=1
    )
    maps = outcome_maps(records, grid=(2, 2))
    np.testing.assert_array_equal(maps.wrap_given_encounter, 1.0)
    assert np.all(maps.n_encounters <= maps.n_trials)
    rates = overall_rates(records)
    assert rates["wrap_given_encounter"]["rate"] == 1.0
    enc = rates["encounter"]
    assert enc["low"] < enc["rate"] < enc["high"]


def test_placements_outside_workspace_are_refused():
    records, _ = synthetic_records(grid=(2, 2), per_cell=1, n_steps=30, seed=0)
    meta = dict(records.meta, workspace=[0.0, 0.1, 0.0, 0.1])
    import dataclasses

    with pytest.raises(InputError, match="outside meta.workspace"):
        outcome_maps(dataclasses.replace(records, meta=meta), grid=(2, 2))


def _write_log(path, meta):
    from jaxiil.triallog import write_trial

    k = 3
    obs = np.tile(np.eye(3).ravel(), (k, 4))  # four identity rotations a step
    write_trial(
        path,
        meta=meta,
        t=np.arange(k, dtype=float),
        actions=np.zeros((k, 4)),
        obs=obs,
        base_position=np.zeros((k, 3)),
    )


def test_trial_marks_from_logs_and_table(tmp_path):
    for i, (xy, ok) in enumerate([([0.1, 0.0], True), ([-0.1, 0.05], False)]):
        meta = {"source": "robot", "object": "cylinder", "object_xy": xy, "success": ok}
        _write_log(tmp_path / f"trial{i}.npz", meta)
    marks = load_trial_marks([str(tmp_path / "trial0.npz"), str(tmp_path / "trial1.npz")])
    np.testing.assert_array_equal(marks.success, [True, False])
    np.testing.assert_allclose(marks.object_xy, [[0.1, 0.0], [-0.1, 0.05]])

    np.savez(tmp_path / "table.npz", object_xy=np.zeros((3, 2)), success=np.array([1, 0, 1]))
    assert load_trial_marks([str(tmp_path / "table.npz")]).success.sum() == 2


def test_trial_marks_errors(tmp_path):
    _write_log(tmp_path / "unknown.npz", {"source": "robot", "success": None, "object_xy": [0, 0]})
    with pytest.raises(InputError, match="success"):
        load_trial_marks([str(tmp_path / "unknown.npz")])
    # a log that breaks the trial-log format is refused by its reader
    np.savez(tmp_path / "broken.npz", t=np.zeros(3), meta=np.array('{"source": "robot"}'))
    with pytest.raises(InputError, match="broken.npz"):
        load_trial_marks([str(tmp_path / "broken.npz")])
    np.savez(tmp_path / "table.npz", object_xy=np.zeros((2, 3)), success=np.ones(2))
    with pytest.raises(InputError, match=r"object_xy \(N, 2\)"):
        load_trial_marks([str(tmp_path / "table.npz")])
    with pytest.raises(InputError, match="success must be"):
        TrialMarks(np.zeros((2, 2)), np.zeros(3))
