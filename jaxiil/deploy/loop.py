"""One trial on the robot: calibrate, run the policy, lift, and record everything.

Timeline (t = 0 at the first control step; calibration frames get negative times):

1. the IMU reader starts; the arm hangs still for `trial.calibration_s` (gyro bias and initial
   orientation of each IMU); the servos are opened (torque on) and the base link;
2. for `trial.duration_s`: at `trial.control_hz` the policy maps the observation to an action,
   the base gets its next target and the tendon targets are re-aimed; at `motors.send_hz` the
   interpolated tendon targets are sent and the servos read back;
3. the scripted lift: base z rises by `lift.height_m` over `lift.duration_s` (tendons held),
   holds `lift.hold_s`, and comes back down as slowly;
4. the tendons are released, the journal closed and converted to the trial log (`.npz`).

The watchdog (IMU stall or read error, servo fault, Ctrl-C) ends the trial at once, releasing
the tendons and stopping the base; the trial log is still written from what was measured.
"""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import InputError
from .base import Base, BaseCommand, make_base
from .config import RobotConfig
from .faults import HardwareFault
from .imu import Frame, ImuReader, OrientationEstimator
from .journal import Journal, journal_to_trial
from .motors import TargetInterpolator, TendonMotors
from .policy import NumpyPolicy
from .watchdog import Watchdog

log = logging.getLogger("jaxiil.deploy.loop")

COMPLETED = "completed"


@dataclass
class TrialResult:
    """What a trial ended with.

    Attributes:
      reason: `completed`, or the watchdog's reason.
      trial_path: the `.npz` trial log, or None if no control step was made.
      journal_path: the journal beside it.
      steps: control steps made.
      stats: frame and servo counters.
    """

    reason: str
    trial_path: Path | None
    journal_path: Path
    steps: int
    stats: dict = field(default_factory=dict)

    @property
    def completed(self) -> bool:
        return self.reason == COMPLETED


class _FrameSink:
    """IMU frames -> orientation filters and journal; frames before t0 wait for t0 to be known."""

    def __init__(self, est: OrientationEstimator, journal: Journal):
        self.est, self.journal = est, journal
        self.t0: float | None = None
        self._pending: list[Frame] = []
        self._lock = threading.Lock()

    def __call__(self, frame: Frame) -> None:
        self.est.on_frame(frame)
        with self._lock:
            if self.t0 is None:
                self._pending.append(frame)
            else:
                self._write(frame)

    def _write(self, frame: Frame) -> None:
        self.journal.write(
            "imu",
            t=round(frame.host_t - self.t0, 6),
            s=frame.sensor,
            ts=frame.stamp_us,
            a=list(frame.accel),
            g=list(frame.gyro),
        )

    def set_t0(self, t0: float) -> None:
        with self._lock:
            self.t0 = t0
            for frame in self._pending:
                self._write(frame)
            self._pending = []


class _Clock:
    """Trial time and waits that end early when the watchdog trips."""

    def __init__(self, clock, wd: Watchdog):
        self.clock, self.wd, self.t0 = clock, wd, clock()

    def now(self) -> float:
        return self.clock() - self.t0

    def sleep_until(self, t: float) -> bool:
        """Waits until trial time t; False if the watchdog tripped."""
        delay = t - self.now()
        if delay > 0:
            self.wd.tripped.wait(delay)
        return not self.wd.tripped.is_set()


def run_trial(
    cfg: RobotConfig,
    policy: NumpyPolicy,
    out_path: str | Path,
    *,
    base: Base | None = None,
    meta: dict | None = None,
    clock=time.monotonic,
) -> TrialResult:
    """Runs one trial and writes its journal and trial log.

    Args:
      cfg: the robot config.
      policy: the loaded policy (reset here).
      out_path: the trial log to write (`.npz`); the journal goes beside it (`.jsonl`).
      base: a base adapter (default: the config's).
      meta: extra meta for the trial log (object, notes).
      clock: monotonic clock, seconds.

    Returns:
      The `TrialResult`.

    Raises:
      InputError: the output already exists.
      HardwareFault: the trial ended before its first control step (a device did not open or
        calibrate); the journal is kept. Later faults end the trial and are in the result.
    """
    out_path = Path(out_path)
    if out_path.exists():
        raise InputError(f"trial log {out_path} exists already; choose another name")
    journal = Journal(out_path.with_suffix(".jsonl"))
    journal.write(
        "header",
        meta={
            "source": "robot",
            "config": cfg.source,
            "policy": policy.header.get("source"),
            "control_hz": cfg.trial.control_hz,
            "send_hz": cfg.motors.send_hz,
            "duration_s": cfg.trial.duration_s,
            "lift": vars(cfg.trial.lift),
            "obs_frame": "R maps sensor to world (z up, zero yaw at calibration), row-major",
            "success": None,
            **(meta or {}),
        },
    )
    est = OrientationEstimator(n_sensors=cfg.imu.n_sensors, beta=cfg.imu.beta)
    sink = _FrameSink(est, journal)
    reader = ImuReader(
        cfg.imu.port, cfg.imu.baudrate, cfg.imu.n_sensors, on_frame=sink, clock=clock
    )
    motors = TendonMotors(cfg.motors, clock=clock)
    base = base if base is not None else make_base(cfg.base.adapter, cfg.base.host, cfg.base.port)

    def imu_check() -> str | None:
        if reader.error:
            return reader.error
        stalled = reader.stalled(
            cfg.imu.stall_timeout_s, first_frame_timeout_s=cfg.imu.first_frame_timeout_s
        )
        if stalled and reader.started_at is not None:
            silent = [s for s in stalled if not reader.has_sent(s)]
            if silent == stalled:
                return (
                    f"IMU stream never started: no frame from sensor(s) {stalled} in "
                    f"{cfg.imu.first_frame_timeout_s} s since the port opened"
                )
            return (
                f"IMU stream stalled: no frame from sensor(s) {stalled} for "
                f"{cfg.imu.stall_timeout_s} s"
            )
        return None

    wd = Watchdog(actions=[motors.release, base.stop], checks=[imu_check])
    failure: BaseException | None = None
    t = _Clock(clock, wd)
    try:
        reader.start()
        wd.start()
        journal.write("event", t=0.0, kind="calibration", msg=f"{cfg.trial.calibration_s} s still")
        t.sleep_until(cfg.trial.calibration_s)
        if wd.tripped.is_set():
            raise _Abort
        cals = est.calibrate_from_collected(
            min_samples=cfg.imu.calibration_min_samples,
            max_gyro_std=cfg.imu.calibration_max_gyro_std,
            gravity_tol=cfg.imu.calibration_gravity_tol,
        )
        motors.open()
        base.open()
        t = _Clock(clock, wd)
        sink.set_t0(t.t0)
        journal.write(
            "event",
            t=0.0,
            kind="calibrated",
            msg="; ".join(
                f"sensor {s}: gyro bias {np.round(c.gyro_bias, 4).tolist()} rad/s, "
                f"|a| {np.linalg.norm(c.accel_mean):.3f}"
                for s, c in enumerate(cals)
            ),
        )
        if abs(policy.control_hz - cfg.trial.control_hz) > 1e-9:
            journal.write(
                "event",
                t=0.0,
                kind="note",
                msg=(f"policy trained at {policy.control_hz} Hz, run at {cfg.trial.control_hz} Hz"),
            )
        last_base = _policy_phase(cfg, policy, est, motors, base, journal, wd, t)
        if not wd.tripped.is_set():
            _lift_phase(cfg, motors, base, journal, wd, t, last_base)
    except _Abort:
        pass
    except HardwareFault as err:
        wd.trip(str(err))
    except BaseException as err:
        # a bug, a bad observation or an early Ctrl-C: make the hardware safe and keep the
        # record first, then let it propagate
        wd.trip(f"{type(err).__name__}: {err}")
        failure = err
    finally:
        reason = wd.reason or COMPLETED
        if wd.tripped.is_set():
            wd.run_actions()
            journal.write("event", t=round(t.now(), 6), kind="watchdog", msg=reason)
        wd.stop()
        problems = motors.close()
        for p in problems:
            journal.write("event", t=round(t.now(), 6), kind="release-failed", msg=p)
        base.close()
        reader.stop()
        sink.set_t0(sink.t0 if sink.t0 is not None else t.t0)
        stats = {
            **vars(reader.stats),
            "filter_gaps": est.gaps,
            "servo_missed": motors.missed.tolist(),
        }
        journal.write("end", t=round(t.now(), 6), reason=reason, stats=stats)
        journal.close()
    steps = journal.counts.get("step", 0)
    trial_path = journal_to_trial(journal.path, out_path) if steps else None
    if failure is not None:
        raise failure
    if trial_path is None and reason != COMPLETED and "Ctrl-C" not in reason:
        # nothing moved yet (a device did not open or calibrate): one clear error, no trial
        raise HardwareFault(f"{reason} (no control step was made; journal: {journal.path})")
    return TrialResult(reason, trial_path, journal.path, steps, stats)


class _Abort(Exception):
    """The watchdog tripped before the policy started."""


def _serve_motors(
    motors: TendonMotors, ticks: np.ndarray, journal: Journal, wd: Watchdog, now: float
) -> None:
    motors.send(ticks)
    rb = motors.read_back()
    journal.write(
        "motor",
        t=round(now, 6),
        target=ticks,
        pos=rb.position,
        eff=rb.effort,
        vel=rb.velocity,
        hw=rb.hardware_error,
        ok=rb.ok,
    )
    fault = motors.check(rb)
    if fault:
        wd.trip(fault)


def _policy_phase(cfg, policy, est, motors, base, journal, wd, t: _Clock):
    """The policy at control_hz, the servos at send_hz, until duration_s.

    Returns:
      (3,) the last base target.
    """
    period = 1.0 / cfg.trial.control_hz
    send_period = 1.0 / cfg.motors.send_hz
    interp = TargetInterpolator(period)
    command = BaseCommand(cfg.base.mode, cfg.base.max_speed_m_s, cfg.base.workspace)
    policy.reset()
    target = np.zeros(3)
    k = j = 0
    while not wd.tripped.is_set():
        now = t.now()
        next_step, next_send = k * period, j * send_period
        if next_step >= cfg.trial.duration_s and next_send >= cfg.trial.duration_s:
            break
        if now >= next_step and next_step < cfg.trial.duration_s:
            obs = est.observation()
            action = policy.step(obs)
            target = command.update(action[2:4], period)
            base.move_to(now, target)
            interp.set(now, motors.command_to_ticks(action[:2]))
            # a gated actor's phase reading, P(first contact made), logged with its step so that
            # a trial shows when the policy believed it had touched the object
            reading = (
                {}
                if policy.last_phase_reading is None
                else {"phase": round(policy.last_phase_reading, 6)}
            )
            journal.write(
                "step",
                t=round(now, 6),
                obs=obs,
                mapped=policy.last_mapped_obs,
                action=action,
                base=target,
                **reading,
            )
            k += 1
        elif now >= next_send and next_send < cfg.trial.duration_s:
            _serve_motors(motors, np.rint(interp.at(now)).astype(np.int64), journal, wd, now)
            j += 1
        else:
            t.sleep_until(min(x for x in (next_step, next_send) if x < cfg.trial.duration_s))
    return target


def _lift_phase(cfg, motors, base, journal, wd, t: _Clock, start: np.ndarray) -> None:
    """Base z up by height over duration, hold, back down; tendons hold their last targets."""
    lift = cfg.trial.lift
    journal.write("event", t=round(t.now(), 6), kind="lift", msg=f"{lift.height_m} m")
    held = motors.last_target
    if held is None:
        held = motors.command_to_ticks(np.zeros(len(cfg.motors.servos)))
    period = 1.0 / cfg.motors.send_hz
    t_start = t.now()
    phases = ((lift.duration_s, 0.0, 1.0), (lift.hold_s, 1.0, 1.0), (lift.duration_s, 1.0, 0.0))
    for duration, z_from, z_to in phases:
        n = max(1, int(round(duration / period)))
        for i in range(1, n + 1):
            if not t.sleep_until(t_start + i * period):
                return
            z = lift.height_m * (z_from + (z_to - z_from) * i / n)
            pos = np.array([start[0], start[1], start[2] + z])
            now = t.now()
            base.move_to(now, pos)
            journal.write("lift", t=round(now, 6), base=pos)
            _serve_motors(motors, held, journal, wd, now)
        t_start = t.now()
