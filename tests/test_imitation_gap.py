"""imitation_gap.py's summary (the rollout itself needs a trained run)."""

import numpy as np
import pytest

from tests.scripts import load_script

gap = load_script("imitation_gap")


def test_base_cosine_tells_heading_elsewhere_from_moving_slower():
    t = np.array([[1.0, 0.0], [0.0, 1.0], [0.6, 0.8]])
    assert gap.base_cosine(0.3 * t, t) == pytest.approx(1.0)  # slower, same heading
    assert gap.base_cosine(-t, t) == pytest.approx(-1.0)
    assert gap.base_cosine(t[:, ::-1] * [1.0, -1.0], t) == pytest.approx(0.0)  # turned 90 deg
    # rows where either stands still (under min_speed) are left out, and none left: None
    slow = np.array([[0.05, 0.0], [0.0, 1.0], [0.6, 0.8]])
    assert gap.base_cosine(slow, -t) == pytest.approx(-1.0)
    assert gap.base_cosine(0.01 * t, t) is None


def test_summary_rows_start_at_the_contact_and_split_the_gap_by_outcome():
    # 2 envs, 4 steps; env 0 (lifted) touches at step 1, env 1 (not) at step 2
    active = np.array([[False, False], [True, False], [True, True], [True, True]])
    iip = np.zeros((4, 2, 4))
    teacher = np.zeros((4, 2, 4))
    teacher[..., 0] = 1.0  # tendon 1: the IIP is off by 1 everywhere
    teacher[:, 1, 2] = 0.5  # env 1's base x: off by 0.5 more
    iip[:, 0, 2:] = [0.4, 0.0]
    teacher[:, 0, 2:] = [0.8, 0.0]  # env 0 heads where its teacher does, at half the speed
    res = gap.summary(iip, teacher, active, np.array([True, False]))
    assert res["success"] == 0.5 and res["encounter"] == 1.0
    assert res["mean_abs_difference_lifted"] == [1.0, 0.0, 0.4, 0.0]
    assert res["mean_abs_difference_not_lifted"] == [1.0, 0.0, 0.5, 0.0]
    rows = {r["steps_after_contact"]: r for r in res["by_steps_after_contact"]}
    assert rows[1]["episodes"] == 2  # each env's own first step after its contact
    assert rows[1]["base_cosine"] == pytest.approx(1.0)  # env 1's IIP stands still: left out
    assert rows[1]["iip_base_speed"] == pytest.approx(0.2)
    assert rows[1]["teacher_base_speed"] == pytest.approx(0.65)
