"""The robot's configuration: a YAML file (experiments/robot.yaml) read into frozen dataclasses.

Every key is checked: an unknown key, a missing required key or a value of the wrong type is an
`InputError` naming the key's path (e.g. `motors.servos[1].center`).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from ..errors import InputError
from ..yamlio import Loader as YamlLoader
from .base import Workspace
from .motors import MotorsConfig, ServoConfig


@dataclass(frozen=True)
class LiftConfig:
    """The scripted lift after the trial: base z rises by `height_m` in `duration_s`, then holds."""

    height_m: float = 0.15
    duration_s: float = 5.0
    hold_s: float = 3.0


@dataclass(frozen=True)
class TrialConfig:
    """One trial: how long, how fast, where its record goes."""

    duration_s: float = 140.0
    control_hz: float = 1.0
    calibration_s: float = 3.0
    out_dir: str = "trials"
    lift: LiftConfig = LiftConfig()


@dataclass(frozen=True)
class ImuConfig:
    """The IMU board's serial stream and the orientation filters."""

    port: str
    baudrate: int = 115200
    n_sensors: int = 4
    beta: float = 0.05
    stall_timeout_s: float = 0.5
    first_frame_timeout_s: float = 2.0
    calibration_min_samples: int = 50
    calibration_max_gyro_std: float = 0.05
    calibration_gravity_tol: float = 1.0


@dataclass(frozen=True)
class BaseConfig:
    """The manipulator link."""

    adapter: str = "dry-run"
    host: str = "127.0.0.1"
    port: int = 9870
    mode: str = "velocity"
    max_speed_m_s: float = 0.05
    workspace: Workspace = Workspace()


@dataclass(frozen=True)
class RobotConfig:
    trial: TrialConfig
    imu: ImuConfig
    motors: MotorsConfig
    base: BaseConfig
    source: str = "<dict>"


_MISSING = object()


class _Section:
    """One mapping of the YAML, with its dotted path for messages."""

    def __init__(self, data: Any, path: str):
        if not isinstance(data, dict):
            raise InputError(f"robot config: '{path}' must be a mapping, got {type(data).__name__}")
        self.data, self.path, self.used = data, path, set()

    def _key(self, key: str) -> str:
        return f"{self.path}.{key}" if self.path else key

    def get(self, key: str, kind: type | tuple, default: Any = _MISSING, check=None) -> Any:
        self.used.add(key)
        if key not in self.data:
            if default is _MISSING:
                raise InputError(f"robot config: '{self._key(key)}' is required")
            return default
        value = self.data[key]
        kinds = kind if isinstance(kind, tuple) else (kind,)
        # YAML gives ints for whole numbers: accept them where floats are expected
        if float in kinds and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        if not isinstance(value, kinds) or (isinstance(value, bool) and bool not in kinds):
            names = " or ".join(k.__name__ for k in kinds)
            raise InputError(f"robot config: '{self._key(key)}' must be {names}, got {value!r}")
        if check is not None and not check(value):
            raise InputError(f"robot config: '{self._key(key)}' = {value!r} is out of range")
        return value

    def sub(self, key: str, required: bool = False) -> _Section:
        self.used.add(key)
        if key not in self.data:
            if required:
                raise InputError(f"robot config: section '{self._key(key)}' is required")
            return _Section({}, self._key(key))
        return _Section(self.data[key], self._key(key))

    def done(self) -> None:
        extra = sorted(set(self.data) - self.used)
        if extra:
            raise InputError(
                f"robot config: unknown key '{self._key(extra[0])}' "
                f"(known: {', '.join(sorted(self.used))})"
            )


def _positive(v) -> bool:
    return v > 0


def _non_negative(v) -> bool:
    return v >= 0


def _range(sec: _Section, key: str, default: tuple[float, float]) -> tuple[float, float]:
    value = sec.get(key, list, list(default))
    if len(value) != 2 or not all(isinstance(v, int | float) for v in value) or value[0] > value[1]:
        raise InputError(f"robot config: '{sec._key(key)}' must be [low, high], got {value!r}")
    return float(value[0]), float(value[1])


def parse_config(data: Any, source: str = "<dict>") -> RobotConfig:
    """Checks a decoded YAML document and builds the config.

    Args:
      data: the YAML's top-level mapping.
      source: the file name, kept for the trial log's meta.

    Returns:
      The frozen config.

    Raises:
      InputError: naming the first bad key.
    """
    top = _Section(data, "")
    t = top.sub("trial")
    lift = t.sub("lift")
    lift_cfg = LiftConfig(
        height_m=lift.get("height_m", float, 0.15, _non_negative),
        duration_s=lift.get("duration_s", float, 5.0, _positive),
        hold_s=lift.get("hold_s", float, 3.0, _non_negative),
    )
    lift.done()
    trial = TrialConfig(
        duration_s=t.get("duration_s", float, 140.0, _positive),
        control_hz=t.get("control_hz", float, 1.0, _positive),
        calibration_s=t.get("calibration_s", float, 3.0, _positive),
        out_dir=t.get("out_dir", str, "trials"),
        lift=lift_cfg,
    )
    t.done()
    i = top.sub("imu", required=True)
    imu = ImuConfig(
        port=i.get("port", str),
        baudrate=i.get("baudrate", int, 115200, _positive),
        n_sensors=i.get("n_sensors", int, 4, lambda v: v == 4),
        beta=i.get("beta", float, 0.05, _non_negative),
        stall_timeout_s=i.get("stall_timeout_s", float, 0.5, _positive),
        first_frame_timeout_s=i.get("first_frame_timeout_s", float, 2.0, _positive),
        calibration_min_samples=i.get("calibration_min_samples", int, 50, _positive),
        calibration_max_gyro_std=i.get("calibration_max_gyro_std", float, 0.05, _positive),
        calibration_gravity_tol=i.get("calibration_gravity_tol", float, 1.0, _positive),
    )
    i.done()
    m = top.sub("motors", required=True)
    servo_list = m.get("servos", list)
    if len(servo_list) != 2:
        raise InputError(f"robot config: 'motors.servos' must list 2 servos, got {len(servo_list)}")
    servos = []
    for n, raw in enumerate(servo_list):
        s = _Section(raw, f"motors.servos[{n}]")
        servos.append(
            ServoConfig(
                id=s.get("id", int, check=lambda v: 0 <= v <= 252),
                center=s.get("center", int),
                ticks_per_unit=s.get("ticks_per_unit", float),
                min_position=s.get("min_position", int),
                max_position=s.get("max_position", int),
            )
        )
        s.done()
    if servos[0].id == servos[1].id:
        raise InputError(f"robot config: both servos have id {servos[0].id}")
    motors = MotorsConfig(
        port=m.get("port", str),
        baudrate=m.get("baudrate", int, 1_000_000, _positive),
        servos=tuple(servos),
        send_hz=m.get("send_hz", float, 5.0, _positive),
        effort_limit=m.get("effort_limit", int, 800, _positive),
        effort_reads=m.get("effort_reads", int, 3, _positive),
        packet_timeout_ms=m.get("packet_timeout_ms", float, 34.0, _positive),
        max_missed=m.get("max_missed", int, 3, _positive),
    )
    m.done()
    b = top.sub("base")
    ws = b.sub("workspace")
    workspace = Workspace(
        x=_range(ws, "x", (-0.25, 0.25)),
        y=_range(ws, "y", (-0.25, 0.25)),
        z=_range(ws, "z", (0.0, 0.3)),
    )
    ws.done()
    base = BaseConfig(
        adapter=b.get("adapter", str, "dry-run", lambda v: v in ("dry-run", "udp")),
        host=b.get("host", str, "127.0.0.1"),
        port=b.get("port", int, 9870, lambda v: 0 < v < 65536),
        mode=b.get("mode", str, "velocity", lambda v: v in ("velocity", "position")),
        max_speed_m_s=b.get("max_speed_m_s", float, 0.05, _positive),
        workspace=workspace,
    )
    b.done()
    top.done()
    if lift_cfg.height_m > workspace.z[1]:
        raise InputError(
            f"robot config: 'trial.lift.height_m' {lift_cfg.height_m} is above the workspace's "
            f"z limit {workspace.z[1]}"
        )
    return RobotConfig(trial, imu, motors, base, source)


def load_config(path: str | os.PathLike) -> RobotConfig:
    """Reads and checks a robot YAML file (see experiments/robot.yaml)."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"robot config {path}: no such file")
    try:
        data = yaml.load(path.read_text(), Loader=YamlLoader)
    except yaml.YAMLError as err:
        msg = f"robot config {path}: not valid YAML ({err})".replace("\n", " ")
        raise InputError(msg) from None
    try:
        return parse_config(data, str(path))
    except InputError as err:
        raise InputError(str(err).replace("robot config:", f"robot config {path}:", 1)) from None
