"""The trial journal: records, conversion to a trial log, recovery of a cut journal."""

import numpy as np
import pytest

from jaxiil.deploy.journal import Journal, journal_to_trial, read_journal, recover_journal
from jaxiil.errors import InputError
from jaxiil.triallog import read_trial


def _fill(path, steps=3, end=True, phase=()):
    j = Journal(path)
    j.write("header", meta={"source": "robot", "object": "stick"})
    eye = np.tile(np.eye(3).reshape(9), 4)
    for k in range(steps):
        for s in range(4):
            j.write("imu", t=k + 0.01 * s, s=s, ts=1000 * k + s, a=[0, 0, 9.81], g=[0.1 * s, 0, 0])
        reading = {"phase": phase[k]} if k < len(phase) else {}
        j.write(
            "step",
            t=float(k),
            obs=eye,
            mapped=eye,
            action=np.array([0.1, -0.2, 0.3, 1.0]),
            base=[0.01 * k, 0, 0],
            **reading,
        )
        j.write(
            "motor",
            t=k + 0.5,
            target=[2048, 2048],
            pos=[2050, 2040],
            eff=[1, -1],
            vel=[0, 0],
            hw=[0, 0],
            ok=[True, True],
        )
    j.write("event", t=0.0, kind="start", msg="go")
    j.write("lift", t=steps + 0.1, base=[0, 0, 0.05])
    if end:
        j.write("end", t=steps + 1.0, reason="completed", stats={"crc": 2})
    j.close()
    return path


def test_complete_journal_becomes_a_valid_trial_log(tmp_path):
    out = journal_to_trial(_fill(tmp_path / "a.jsonl"), tmp_path / "a.npz")
    trial = read_trial(out)
    assert trial["t"].tolist() == [0.0, 1.0, 2.0]
    assert trial["actions"].shape == (3, 4) and trial["obs"].shape == (3, 36)
    assert trial["imu_raw"].shape == (3, 4, 6) and trial["imu_t"].tolist() == [0.03, 1.03, 2.03]
    np.testing.assert_allclose(trial["imu_raw"][1, 2, 3], 0.2)
    assert trial["imu_frame_sensor"].tolist() == [0, 1, 2, 3] * 3
    assert trial["motor_position"].tolist() == [[2050, 2040]] * 3
    assert trial["event_kind"].tolist() == ["start"]
    assert trial["lift_base_position"].tolist() == [[0, 0, 0.05]]
    meta = trial["meta"]
    assert meta["complete"] and meta["end_reason"] == "completed" and meta["object"] == "stick"


def test_phase_readings_become_an_extra_only_when_every_step_has_one(tmp_path):
    trial = read_trial(journal_to_trial(_fill(tmp_path / "a.jsonl"), tmp_path / "a.npz"))
    assert "phase_reading" not in trial and "phase_reading_dropped" not in trial["meta"]
    path = _fill(tmp_path / "g.jsonl", phase=(0.1, 0.5, 0.9))
    trial = read_trial(journal_to_trial(path, tmp_path / "g.npz"))
    np.testing.assert_allclose(trial["phase_reading"], [0.1, 0.5, 0.9])
    # a damaged journal whose last step lost its reading keeps the rest of the trial
    path = _fill(tmp_path / "h.jsonl", phase=(0.1, 0.5))
    trial = read_trial(journal_to_trial(path, tmp_path / "h.npz"))
    assert "phase_reading" not in trial and len(trial["t"]) == 3
    assert trial["meta"]["phase_reading_dropped"] == "2 of 3 steps carry one"


def test_cut_journal_is_recovered(tmp_path):
    path = _fill(tmp_path / "b.jsonl", end=False)
    with open(path, "a") as f:
        f.write('{"k":"step","t":9.0,"obs":[1,0')  # a crash in the middle of a line
    records, bad = read_journal(path)
    assert bad == 1 and records[-1]["k"] == "lift"
    trial = read_trial(recover_journal(path))
    assert trial["meta"]["recovered"] and not trial["meta"]["complete"]
    assert trial["meta"]["journal_lines_skipped"] == 1 and len(trial["t"]) == 3


def test_journal_without_steps_or_header_is_refused(tmp_path):
    with pytest.raises(InputError, match="no control step"):
        recover_journal(_fill(tmp_path / "c.jsonl", steps=0))
    (tmp_path / "d.jsonl").write_text('{"k":"imu"}\n')
    with pytest.raises(InputError, match="no header record"):
        read_journal(tmp_path / "d.jsonl")


def test_journal_never_overwrites(tmp_path):
    _fill(tmp_path / "e.jsonl")
    with pytest.raises(InputError, match="exists already"):
        Journal(tmp_path / "e.jsonl")
