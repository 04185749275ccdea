"""experiments/scripts/distill_probe.py's phase bookkeeping (the probe itself needs a run)."""

import numpy as np

from .scripts import load_script


def _script():
    return load_script("distill_probe")


# two episodes (columns) of 6 steps: the first touches at step 2 (a 0.05 N graze, then a
# 0.5 N push at step 4), the second never touches
ACTIVE = np.array([[0, 0], [0, 0], [1, 0], [1, 0], [1, 0], [1, 0]], bool)
FORCE = np.array([[0, 0], [0, 0], [0.05, 0], [0, 0], [0.5, 0], [0, 0]])


def test_the_phase_starts_at_the_first_contact_or_the_first_force_over_the_threshold():
    m = _script()
    env_phase = m.phase_from(ACTIVE, FORCE, None)
    np.testing.assert_array_equal(env_phase[:, 0], [0, 0, 1, 1, 1, 1])
    firm = m.phase_from(ACTIVE, FORCE, 0.3)
    np.testing.assert_array_equal(firm[:, 0], [0, 0, 0, 0, 1, 1])  # stays on once set
    assert not firm[:, 1].any() and not env_phase[:, 1].any()


def test_phase_reading_counts_each_side_and_the_delay():
    m = _script()
    true = m.phase_from(ACTIVE, FORCE, None)
    said = true.copy()
    said[2, 0] = False  # read one step late
    said[0, 1] = True  # one false alarm
    r = m.phase_reading(said, true)
    assert r["phase_accuracy"] == 10 / 12
    assert r["accuracy_before_contact"] == 7 / 8  # 2 + 6 steps before a contact, 1 wrong
    assert r["accuracy_after_contact"] == 3 / 4
    assert r["share_after_contact"] == 4 / 12
    assert r["accuracy_by_steps_after_contact"] == {1: 0.0, 2: 1.0, 3: 1.0}


def test_force_after_contact_is_indexed_from_the_first_touch():
    m = _script()
    f = m.force_after_contact(FORCE, ACTIVE)
    assert f[1]["median_N"] == 0.05 and f[2]["median_N"] == 0.0 and f[3]["median_N"] == 0.5
    assert set(f) == {1, 2, 3}  # step 4 after it is not among the reported delays


def test_errors_split_at_the_first_contact():
    m = _script()
    ref = np.zeros((6, 2, 1))
    teach = np.ones((6, 2, 1))
    pred = np.where(ACTIVE[..., None], 1.0, 0.5)  # the teacher after the contact, off before
    e = m.errors(pred, ref, teach, ACTIVE)
    assert e["reference_before_contact"] == 0.25  # every step before a contact is off by 0.5
    assert e["teacher_after_contact"] == 0.0


def test_the_clock_baseline_picks_the_step_that_reads_the_phase_best():
    m = _script()
    true = m.phase_from(ACTIVE, FORCE, None)
    r = m.clock_reading(true)
    # from step t: t = 0 is right on 4 of 12 steps, t = 1 on 6, every t from 2 on 8 (the
    # touched episode's steps 2..t-1 and the untouched one's t..5 wrong); the first best is 2
    assert r["phase_accuracy"] == 8 / 12
    assert r["from_step"] == 2
    assert r["accuracy_after_contact"] == 1.0 and r["accuracy_before_contact"] == 4 / 8
