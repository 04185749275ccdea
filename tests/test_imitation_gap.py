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


def test_phase_reading_is_scored_by_steps_since_the_touch_beside_a_clock():
    # 3 envs, 6 steps: env 0 has touched before step 2, env 1 before step 3, env 2 never
    phase = np.zeros((6, 3), int)
    phase[2:, 0] = 1
    phase[3:, 1] = 1
    perfect = gap.phase_reading_summary(phase, np.where(phase == 1, 1.0, -1.0))
    rows = {r["steps_after_contact"]: r for r in perfect["by_steps_after_contact"]}
    assert all(r["read_right"] == 1.0 for r in rows.values())
    assert perfect["read_right_before_contact"] == 1.0
    # the clock reads the majority: 0 up to step 2 (1 of 3 touched), 1 from step 3 (2 of 3)
    assert rows[1]["episodes"] == 2 and rows[1]["clock_right"] == 0.5  # env 0 at step 2: wrong
    assert rows[2]["clock_right"] == 1.0
    assert perfect["clock_right_before_contact"] == pytest.approx(8 / 11)  # env 2, steps 3-5
    # a head two steps late reads neither of the first two steps after the touch
    late = np.full((6, 3), -1.0)
    late[4:, 0] = 1.0
    late[5:, 1] = 1.0
    rows = {
        r["steps_after_contact"]: r
        for r in gap.phase_reading_summary(phase, late)["by_steps_after_contact"]
    }
    assert rows[1]["read_right"] == 0.0 and rows[2]["read_right"] == 0.0
    assert rows[3]["read_right"] == 1.0 and rows[3]["episodes"] == 2
