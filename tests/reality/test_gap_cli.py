"""`jaxiil gap`: bad input, robot logs, and the simulate -> diagnose round trip on a tiny case
(the diagnosis must recover a planted stiffness, blind, with its value)."""

import json

import numpy as np
import pytest

from jaxiil.cli import main
from jaxiil.errors import InputError
from jaxiil.reality import replay
from jaxiil.triallog import write_trial


def _rotations(k):
    return np.tile(np.eye(3).reshape(1, 9), (k, 4)).astype(np.float32)


def test_unknown_effect_and_range_are_exit_code_2(tmp_path, capsys):
    assert main(["gap", "simulate", "--effects", "friction=1", "--out", str(tmp_path)]) == 2
    assert "unknown effect 'friction'" in capsys.readouterr().err
    assert main(["gap", "simulate", "--effects", "imu_mass=99", "--out", str(tmp_path)]) == 2
    assert "imu_mass: magnitude 99 g is outside its allowed range [0, 50] g" in (
        capsys.readouterr().err
    )
    args = ["gap", "diagnose", "--logs", str(tmp_path), "--out", str(tmp_path / "r")]
    assert main([*args, "--max-combined", "0"]) == 2
    assert "--max-combined: must be >= 1, got 0" in capsys.readouterr().err


def test_a_malformed_log_is_named(tmp_path):
    bad = tmp_path / "logs"
    bad.mkdir()
    obs = _rotations(3)
    obs[1, :9] *= 2.0  # not a rotation
    np.savez(
        bad / "t0.npz",
        t=np.arange(3) * 0.2,
        actions=np.zeros((3, 4), np.float32),
        obs=obs,
        base_position=np.zeros((3, 3)),
        meta=np.array(json.dumps({"source": "robot"})),
    )
    with pytest.raises(InputError, match=r"t0.npz: key 'obs': row 1, IMU 0 is not a rotation"):
        replay.load_trials(bad)


def test_robot_logs_without_placement_replay_without_an_object(tmp_path):
    for i in range(2):
        write_trial(
            tmp_path / f"robot_{i}.npz",
            meta={"source": "robot", "config": "experiments/robot.yaml", "object": "stick"},
            t=np.arange(4) * 0.2,
            actions=np.zeros((4, 4), np.float32),
            obs=_rotations(4),
            base_position=np.zeros((4, 3)),
        )
    trials = replay.load_trials(tmp_path)
    assert trials.n == 2 and not trials.has_object.any()
    assert np.all(trials.object_xy > 5.0)  # out of reach
    notes = " ".join(trials.notes)
    assert "replayed without an object" in notes and "no simulator config" in notes
    assert "yaw is zeroed at calibration" in notes


@pytest.mark.slow
def test_simulate_then_diagnose_recovers_a_planted_stiffness(tmp_path):
    logs, out = tmp_path / "logs", tmp_path / "report"
    args = ["gap", "simulate", "--effects", "stiffness=0.5", "--trials", "4", "--seed", "1"]
    assert main([*args, "--seconds", "2", "--out", str(logs)]) == 0
    assert len(list(logs.glob("*.npz"))) == 4
    cands = "imu_misalignment,sensor_latency,stiffness,damping"
    args = ["gap", "diagnose", "--logs", str(logs), "--out", str(out), "--effects", cands]
    assert main([*args, "--grad-steps", "0", "--max-combined", "1"]) == 0
    rep = json.loads((out / "report.json").read_text())
    assert rep["max_combined"] == 1 and len(rep["selected"]["effects"]) == 1
    for key in ("gap_nominal_deg", "where", "ranking", "selected"):
        assert key in rep
    for r in rep["ranking"]:
        assert {"effect", "fitted", "gap_after_deg", "shrink"} <= set(r)
        assert r["shrink"] == pytest.approx(1 - r["gap_after_deg"] / rep["gap_nominal_deg"])
    top = rep["ranking"][0]
    assert top["effect"] == "stiffness"
    assert top["fitted"] == pytest.approx(0.5, abs=0.12)
    assert top["shrink"] > 0.6
    assert rep["selected"]["effects"][0]["effect"] == "stiffness"
    assert {"by_sensor_deg", "by_axis_rms_deg", "by_regime_deg", "by_action_deg"} <= set(
        rep["where"]
    )
    for name in ("report.md", "orientations.png", "where.png", "ranking.png"):
        assert (out / name).stat().st_size > 0
