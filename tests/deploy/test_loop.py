"""Whole dry-run trials: emulated IMUs + emulated servos + dry-run base + a random policy."""

import json
import shutil
import threading

import numpy as np
import pytest

from jaxiil.cli import main
from jaxiil.deploy.base import DryRunBase
from jaxiil.deploy.config import load_config
from jaxiil.deploy.loop import run_trial
from jaxiil.deploy.policy import NumpyPolicy
from jaxiil.triallog import read_trial

from .dxl_emulator import TORQUE_ENABLE, DxlBus
from .helpers import dry_run_config, random_policy
from .imu_emulator import ImuEmulator


@pytest.fixture
def rig(tmp_path):
    """Emulated IMU board (streaming) and servo bus, a config for them and a random policy."""
    with ImuEmulator().start() as imu, DxlBus() as bus:
        cfg = load_config(dry_run_config(tmp_path / "robot.yaml", imu.port, bus.port))
        policy = NumpyPolicy.from_file(random_policy(tmp_path / "policy.npz", mapper=(8,)))
        yield cfg, policy, imu, bus, tmp_path


def test_dry_run_trial_writes_a_valid_trial_log(rig):
    cfg, policy, imu, bus, tmp = rig
    base = DryRunBase()
    result = run_trial(cfg, policy, tmp / "trial.npz", base=base, meta={"object": "stick"})
    assert result.completed and result.steps == 4  # 2 s at 2 Hz
    trial = read_trial(result.trial_path)  # the reader's checks pass
    assert trial["meta"]["source"] == "robot" and trial["meta"]["object"] == "stick"
    assert trial["meta"]["complete"] and trial["meta"]["end_reason"] == "completed"
    # steps keep their schedule (k / 2 Hz); a loaded machine may only make them late
    assert np.all(trial["t"] >= np.arange(4) * 0.5 - 1e-9)
    # the logged actions are those of the same policy on the logged observations
    policy.reset()
    np.testing.assert_allclose(policy.run(trial["obs"]), trial["actions"], atol=1e-6)
    assert not np.allclose(trial["obs_mapped"], trial["obs"])  # the mapper was applied
    # servos: targets sent at 5 Hz during the trial and the lift, then the tendons released
    assert len(trial["motor_t"]) >= 10 and trial["motor_ok"].all()
    assert all(s.table[TORQUE_ENABLE] == 0 for s in bus.servos.values())
    assert bus.sync_writes[0].keys() == {1, 2}
    # the base followed the policy, then rose by the lift's height and came back down
    z = trial["lift_base_position"][:, 2]
    assert z.max() == pytest.approx(0.05) and z[-1] == pytest.approx(0.0)
    assert len(base.targets) == 4 + len(z) and base.stops == 0
    assert trial["imu_raw"].shape[1:] == (4, 6) and len(trial["imu_t"]) > 40
    assert trial["imu_t"][0] < 0  # calibration frames come before t = 0
    assert trial["meta"]["stats"]["crc"] == 0
    assert "phase_reading" not in trial  # a version-1 policy has no gate to read


def test_a_gated_policy_logs_its_phase_reading_at_every_step(tmp_path):
    with ImuEmulator().start() as imu, DxlBus() as bus:
        cfg = load_config(dry_run_config(tmp_path / "robot.yaml", imu.port, bus.port))
        policy = NumpyPolicy.from_file(random_policy(tmp_path / "policy.npz", gate=True))
        result = run_trial(cfg, policy, tmp_path / "trial.npz", base=DryRunBase())
    assert result.completed
    trial = read_trial(result.trial_path)
    reading = trial["phase_reading"]
    assert reading.shape == (4,) and np.all((reading > 0) & (reading < 1))
    # the same policy on the logged observations reads the same and acts the same
    policy.reset()
    again, actions = [], []
    for obs in trial["obs"]:
        actions.append(policy.step(obs))
        again.append(policy.last_phase_reading)
    np.testing.assert_allclose(again, reading, atol=1e-6)
    np.testing.assert_allclose(actions, trial["actions"], atol=1e-6)


def test_dry_run_trial_logs_are_read_by_the_gap_diagnosis(rig):
    """The robot's logs feed `jaxiil gap diagnose` as they are (issue 7 / issue 6 contract)."""
    cfg, policy, imu, bus, tmp = rig
    logs = tmp / "logs"
    logs.mkdir()
    result = run_trial(cfg, policy, logs / "trial_0.npz", base=DryRunBase())
    assert result.completed
    # the diagnosis fits on some trials and scores on the others: a second, identical trial
    shutil.copy(result.trial_path, logs / "trial_1.npz")
    out = tmp / "report"
    code = main(
        ["gap", "diagnose", "--logs", str(logs), "--out", str(out), "--effects", "imu_misalignment"]
    )
    assert code == 0
    report = json.loads((out / "report.json").read_text())
    assert np.isfinite(report["gap_nominal_deg"]) and report["gap_nominal_deg"] >= 0.0
    assert [r["effect"] for r in report["ranking"]] == ["imu_misalignment"]
    assert (out / "report.md").exists()


def _after(condition_wait, action):
    """Runs `action` in a thread once `condition_wait()` returns; returns the thread."""
    th = threading.Thread(target=lambda: (condition_wait(), action()), name="fault-injector")
    th.start()
    return th


def test_imu_stall_releases_tendons_and_stops_base(tmp_path):
    # long enough that the stall (1 s after the pause, ~0.6 s in) trips well before the end
    with ImuEmulator().start() as imu, DxlBus() as bus:
        cfg = load_config(dry_run_config(tmp_path / "robot.yaml", imu.port, bus.port, duration=5.0))
        policy = NumpyPolicy.from_file(random_policy(tmp_path / "policy.npz", mapper=(8,)))
        _stall_trial(cfg, policy, imu, bus, tmp_path)


def _stall_trial(cfg, policy, imu, bus, tmp):
    base = DryRunBase()
    th = _after(lambda: bus.wait_sync_writes(3), imu.pause)
    result = run_trial(cfg, policy, tmp / "stall.npz", base=base)
    th.join()
    assert "IMU stream stalled" in result.reason and not result.completed
    assert base.stops == 1
    assert all(s.table[TORQUE_ENABLE] == 0 for s in bus.servos.values())
    trial = read_trial(result.trial_path)
    assert trial["meta"]["end_reason"] == result.reason
    assert "watchdog" in trial["event_kind"].tolist()


def test_a_board_that_never_sends_ends_the_trial_before_anything_moves(tmp_path):
    from jaxiil.deploy.faults import HardwareFault

    emu = ImuEmulator()  # never started: the port opens, no frame ever comes
    try:
        with DxlBus() as bus:
            cfg = load_config(
                dry_run_config(
                    tmp_path / "robot.yaml",
                    emu.port,
                    bus.port,
                    calibration_s=1.5,
                    imu_extra={"first_frame_timeout_s": 0.5},
                )
            )
            policy = NumpyPolicy.from_file(random_policy(tmp_path / "policy.npz"))
            base = DryRunBase()
            with pytest.raises(
                HardwareFault,
                match=r"IMU stream never started: no frame from "
                r"sensor\(s\) \[0, 1, 2, 3\] in 0.5 s .*no control step",
            ):
                run_trial(cfg, policy, tmp_path / "t.npz", base=base)
            assert not bus.sync_writes and not base.targets
    finally:
        emu.close()


def test_servo_that_stops_answering_ends_the_trial(rig):
    cfg, policy, imu, bus, tmp = rig
    base = DryRunBase()

    def silence():
        with bus.lock:
            bus.servos[2].answering = False

    th = _after(lambda: bus.wait_sync_writes(2), silence)
    result = run_trial(cfg, policy, tmp / "servo.npz", base=base)
    th.join()
    assert result.reason == "servo 2: no answer to 2 reads in a row"
    assert bus.servos[1].table[TORQUE_ENABLE] == 0 and base.stops == 1
    trial = read_trial(result.trial_path)
    assert not trial["motor_ok"][-1, 1] and trial["motor_ok"][-1, 0]


def test_existing_output_is_refused(rig):
    cfg, policy, imu, bus, tmp = rig
    (tmp / "x.npz").write_bytes(b"")
    from jaxiil.errors import InputError

    with pytest.raises(InputError, match="exists already"):
        run_trial(cfg, policy, tmp / "x.npz", base=DryRunBase())


def test_arm_moving_during_calibration_is_refused_before_anything_moves(tmp_path):
    rng = np.random.default_rng(0)

    def shaking(t):
        return np.tile([0.0, 0.0, 9.81], (4, 1)), rng.normal(0, 0.5, (4, 3))

    from jaxiil.deploy.faults import HardwareFault

    with ImuEmulator(motion=shaking).start() as imu, DxlBus() as bus:
        cfg = load_config(dry_run_config(tmp_path / "robot.yaml", imu.port, bus.port))
        policy = NumpyPolicy.from_file(random_policy(tmp_path / "policy.npz"))
        base = DryRunBase()
        with pytest.raises(HardwareFault, match="sensor 0 moved .*no control step"):
            run_trial(cfg, policy, tmp_path / "t.npz", base=base)
        assert not bus.sync_writes and not base.targets
        assert all(not s.writes for s in bus.servos.values())  # the servos were never touched
    assert (tmp_path / "t.jsonl").is_file() and not (tmp_path / "t.npz").exists()
