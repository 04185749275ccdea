import numpy as np
import pytest

from jaxiil.analysis.encounters import (
    action_displacement,
    align,
    first_encounter_times,
    pre_post_steps,
    quartiles,
)
from jaxiil.analysis.synthetic import synthetic_records


def test_align_offsets_and_padding():
    values = np.arange(12, dtype=float).reshape(2, 6)
    valid = np.array([[1, 1, 1, 1, 1, 1], [1, 1, 1, 0, 0, 0]], bool)
    out, offsets = align(values, np.array([1, 2]), valid, before=2, after=2)
    np.testing.assert_array_equal(offsets, [-2, -1, 0, 1])
    np.testing.assert_array_equal(out[0], [np.nan, 0, 1, 2])
    np.testing.assert_array_equal(out[1], [6, 7, 8, np.nan])


def test_displacement_recovers_planted_shift():
    records, truth = synthetic_records(
        grid=(3, 3), per_cell=4, n_steps=60, action_shift=1.0, action_noise=0.1, seed=2
    )
    d = action_displacement(records, window=10)
    assert d.size == records.encountered.sum()
    # window means of 10 steps of noise 0.1 move the distance by a few hundredths at most
    assert np.median(d) == pytest.approx(1.0, abs=0.06)
    q = quartiles(d)
    assert q["q25"] <= q["median"] <= q["q75"]


def test_times_in_seconds_and_masks_disjoint(small_set):
    records, _ = small_set
    t = first_encounter_times(records)
    np.testing.assert_allclose(t, records.encounter_step[records.encountered] / 5.0)
    pre, post = pre_post_steps(records)
    assert not np.any(pre & post)
    assert not np.any((pre | post)[~records.encountered])
    assert np.all(records.phase[post] == 1) and np.all(records.phase[pre] == 0)


def test_imu_rotation_from_encounter_measures_a_known_turn(small_set):
    import dataclasses

    from jaxiil.analysis.encounters import imu_rotation_from_encounter

    records, _ = small_set
    # every IMU turns about z by 0.05 rad a step; relative to step enc - 1 the angle at offset j
    # is 0.05 (j + 1) rad, whatever the episode
    k = np.arange(records.n_steps) * 0.05
    c, s = np.cos(k), np.sin(k)
    rz = np.zeros((records.n_steps, 3, 3))
    rz[:, 0, 0], rz[:, 0, 1], rz[:, 1, 0], rz[:, 1, 1], rz[:, 2, 2] = c, -s, s, c, 1.0
    obs = np.broadcast_to(np.tile(rz.reshape(records.n_steps, 9), (1, 4)), records.obs.shape)
    turned = dataclasses.replace(records, obs=obs.copy())
    angles, offsets = imu_rotation_from_encounter(turned, before=0, after=5)
    want = np.degrees(0.05 * (offsets + 1))
    finite = np.isfinite(angles)
    assert finite.mean() > 0.9
    np.testing.assert_allclose(
        np.where(finite, angles, 0), np.where(finite, want[None, :, None], 0), atol=1e-3
    )
