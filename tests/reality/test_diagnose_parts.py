"""Pieces of the diagnosis that need no simulator: the sweep's refinement, the breakdown, the
closed-form misalignment, the self-check's scoring."""

import numpy as np
import pytest

from jaxiil.reality import diagnose, rotations, selfcheck, trials
from jaxiil.reality.replay import TrialSet


def test_parabola_refinement_finds_the_vertex_of_a_quadratic_loss():
    grid = np.array([-0.35, 0.0, 0.3, 0.65])
    loss = (grid - 0.41) ** 2 + 0.2
    assert diagnose._refine(grid, loss) == pytest.approx(0.41, abs=1e-9)
    assert diagnose._refine(grid, (grid - 2.0) ** 2) == pytest.approx(0.65)  # at the edge
    assert diagnose._curvature(grid, loss) == pytest.approx(2.0)


def _trialset(real, mask=None):
    n, k = real.shape[:2]
    return TrialSet(
        actions=np.zeros((n, k, 4), np.float32),
        obs=real,
        mask=np.ones((n, k), bool) if mask is None else mask,
        object_xy=np.zeros((n, 2)),
        object_yaw=np.zeros(n),
        has_object=np.ones(n, bool),
        names=[f"t{i}" for i in range(n)],
        sources=["reality-model"] * n,
        cfg=trials.trial_config(seconds=2.0),
    )


def test_breakdown_of_a_constant_offset_about_one_sensor_axis():
    rng = np.random.default_rng(0)
    n, k = 2, 10
    sim = rotations.np_axis_angle(rng.normal(size=(n, k, 4, 3)), rng.uniform(0, 1, (n, k, 4)))
    offset = rotations.np_axis_angle(np.array([0.0, 1.0, 0.0]), np.radians([1.0, 2.0, 3.0, 4.0]))
    real = sim @ offset  # sensor-frame offset about y, 1..4 deg by sensor
    w = diagnose.where_breakdown(_trialset(real), sim, np.zeros((n, k), bool))
    np.testing.assert_allclose(w["by_sensor_deg"], [1.0, 2.0, 3.0, 4.0], atol=1e-9)
    np.testing.assert_allclose(w["by_axis_rms_deg"]["y"], [1.0, 2.0, 3.0, 4.0], atol=1e-9)
    np.testing.assert_allclose(w["by_axis_rms_deg"]["x"], 0.0, atol=1e-9)
    assert w["overall_deg"] == pytest.approx(2.5)
    assert w["by_regime_deg"]["contact"] is None  # no contact step
    assert w["by_regime_deg"]["high_frequency_rms"] < 1.0  # a constant is low frequency


def test_rotation_averaging_recovers_a_mounting_rotation_under_noise():
    rng = np.random.default_rng(1)
    true = rotations.np_axis_angle(rng.normal(size=(4, 3)), np.radians(np.full(4, 5.0)))
    sim = rotations.np_axis_angle(rng.normal(size=(50, 4, 3)), rng.uniform(0, 2, (50, 4)))
    noise = rotations.np_axis_angle(rng.normal(size=(50, 4, 3)), np.radians(0.5))
    real = sim @ true @ noise
    rel = (np.swapaxes(sim, -1, -2) @ real).sum(axis=0)
    got = rotations.np_project_so3(rel)
    assert rotations.np_geodesic_deg(got, true).max() < 0.3


def test_selfcheck_scoring_counts_top1_and_confusions():
    def rec(truth, top, left):
        return {
            "truth": {truth: 1.0},
            "kind": "single",
            "top": top,
            "remaining_after_top": left,
            "remaining_after_true": {truth: left},
            "selected": [top],
        }

    records = [rec("stiffness", "stiffness", 0.1), rec("imu_mass", "stiffness", 0.3)]
    res = selfcheck.summarise(records)
    assert res["top1_rate"] == 0.5 and not res["floors_met"]
    assert res["confusion"]["imu_mass"]["stiffness"] == 1
    assert res["confused_pairs"] == [["imu_mass", "stiffness"]]
    assert res["remaining_after_true_worst"] == pytest.approx(0.3)


def test_magnitudes_drawn_for_the_selfcheck_are_plausible_and_not_tiny():
    rng = np.random.default_rng(0)
    from jaxiil.reality.effects import NAMES, SPECS

    for name in NAMES:
        lo, hi = SPECS[name].plausible
        for _ in range(20):
            v = selfcheck.draw_magnitude(rng, name)
            assert lo <= v <= hi and abs(v) >= 0.29 * min(abs(b) for b in (lo, hi) if b != 0)
