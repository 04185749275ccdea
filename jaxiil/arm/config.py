"""Typed, frozen configuration of the soft arm and the blind-grasp task, loaded from YAML.

The tree mirrors `experiments/configs/arm_default.yaml` (every key commented there):

    ArmEnvConfig
      arm:      ArmConfig       rod geometry and material
      tendons:  TendonConfig    routing, servo and tendon elasticity
      base:     BaseConfig      workspace and the 3-axis PID
      sensors:  SensorConfig    IMU positions
      object:   ObjectConfig    the rigid object and its placement
      task:     TaskConfig      control rate, episode and lift test
      coverage: CoverageConfig  exploration grid
      rewards:  RewardConfig    reward weights

A field listed in `RANDOMISABLE` may be given as a range `[lo, hi]`; it is drawn uniformly per
environment at reset (domain randomisation). Every other field takes one value. Unknown keys,
wrong types and values out of range raise `jaxiil.errors.InputError` naming the key.
Derived values (substeps per control step, episode length, shear modulus) are properties.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from jaxiil.errors import InputError

Range = tuple[float, float]


def _as_range(value: float | Range) -> Range:
    """(lo, hi) of a value that is a scalar or a range."""
    if isinstance(value, tuple):
        return value
    return (float(value), float(value))


@dataclass(frozen=True)
class ArmConfig:
    """The soft arm: a Cosserat rod hanging from the base (reference arm of the paper's model)."""

    n_elem: int = 20
    length: float = 0.30
    radius: float = 0.012
    density: float = 1100.0
    youngs_modulus: float | Range = 1.0e6
    poisson_ratio: float = 0.5
    damping: float | Range = 2.0
    base_height: float = 0.32

    def shear_ratio(self) -> float:
        """G / E = 1 / (2 (1 + nu)) (isotropic material; 1/3 for an incompressible one)."""
        return 1.0 / (2.0 * (1.0 + self.poisson_ratio))


@dataclass(frozen=True)
class TendonConfig:
    """Two tendons, their routing and their position-controlled servos."""

    routing: str = "helix"
    offset: float = 0.008
    turns: float = 0.5
    phase_deg: float = 0.0
    start: float = 0.0
    split: float = 0.3
    stiffness: float | Range = 1.0e4
    slack: float = 0.001
    max_pull: float = 0.05
    speed: float = 0.05
    friction: float = 0.0
    friction_length: float = 5.0e-4
    stall_tension: float = 0.0  # N; the most a servo's torque pulls (0: no limit)


@dataclass(frozen=True)
class BaseConfig:
    """Workspace of the base and its PID (designed from a settling time and an overshoot)."""

    workspace_x: tuple[float, float] = (-0.15, 0.15)
    workspace_y: tuple[float, float] = (-0.15, 0.15)
    start: tuple[float, float] = (0.0, 0.0)
    speed: float = 0.1
    settling_time: float = 0.4
    overshoot: float = 0.05
    integral_pole_ratio: float = 5.0


@dataclass(frozen=True)
class SensorConfig:
    """IMU positions as fractions of the arm's length, base to tip."""

    imu_fractions: tuple[float, float, float, float] = (0.2, 0.45, 0.7, 0.95)
    raw: bool = False
    # diagnostic only, never for a robot: the observation also carries the privileged phase
    # (0 before the encounter, 1 from the step it begins), so a run can tell what the policy
    # would learn if it could perceive the encounter (docs/arm.md, "The phase oracle")
    phase_oracle: bool = False


@dataclass(frozen=True)
class ObjectConfig:
    """The rigid object on the ground and where it is placed."""

    shape: str = "cylinder"
    radius: float | Range = 0.035
    height: float | Range = 0.14
    mass: float | Range = 0.1
    friction: float | Range = 0.6
    ground_friction: float | Range = 0.5
    region_x: tuple[float, float] = (-0.15, 0.15)
    region_y: tuple[float, float] = (-0.15, 0.15)
    clearance: float = 0.01


@dataclass(frozen=True)
class TaskConfig:
    """Control rate, substep, episode length and the lift test."""

    control_hz: float = 5.0
    dt: float = 1.0e-4
    samples_per_step: int = 4
    task_time: float = 40.0
    lift_height: float = 0.05
    lift_time: float = 2.0
    hold_time: float = 1.0
    contact_threshold: float = 0.01
    encounter_force: float = 0.0
    settle_time: float = 2.0

    @property
    def substeps(self) -> int:
        """Rod substeps per control step."""
        return int(round(1.0 / (self.control_hz * self.dt)))

    @property
    def control_dt(self) -> float:
        """Seconds per control step."""
        return self.substeps * self.dt

    @property
    def task_steps(self) -> int:
        """Control steps before the lift starts."""
        return int(round(self.task_time * self.control_hz))

    @property
    def lift_steps(self) -> int:
        """Control steps of the lift (rise then hold)."""
        return int(round((self.lift_time + self.hold_time) * self.control_hz))

    @property
    def episode_steps(self) -> int:
        """Control steps of a whole episode."""
        return self.task_steps + self.lift_steps


@dataclass(frozen=True)
class CoverageConfig:
    """The grid over which the arm's projection counts as exploration."""

    cells: int = 12
    margin: float = 0.05


@dataclass(frozen=True)
class RewardConfig:
    """Weights of the exploration and grasp rewards (see `jaxiil.arm.rewards`)."""

    new_cell: float = 1.0
    tip_oscillation: float = 1.0
    exploration_knock_over: float = 0.0  # beyond the paper: the search pays for toppling the object
    exploration_encounter: float = 0.0  # beyond the paper: paid once, when the encounter begins
    contact: float = 1.0
    enclosure: float = 5.0
    force: float = 0.1
    force_limit: float = 5.0
    knock_over: float = 5.0
    contact_loss: float = 1.0
    success: float = 20.0
    exploration_scale: float = 1.0
    grasp_scale: float = 1.0


@dataclass(frozen=True)
class ArmEnvConfig:
    """The whole configuration of the blind-grasp env."""

    arm: ArmConfig = field(default_factory=ArmConfig)
    tendons: TendonConfig = field(default_factory=TendonConfig)
    base: BaseConfig = field(default_factory=BaseConfig)
    sensors: SensorConfig = field(default_factory=SensorConfig)
    object: ObjectConfig = field(default_factory=ObjectConfig)
    task: TaskConfig = field(default_factory=TaskConfig)
    coverage: CoverageConfig = field(default_factory=CoverageConfig)
    rewards: RewardConfig = field(default_factory=RewardConfig)


SECTIONS: dict[str, type] = {
    "arm": ArmConfig,
    "tendons": TendonConfig,
    "base": BaseConfig,
    "sensors": SensorConfig,
    "object": ObjectConfig,
    "task": TaskConfig,
    "coverage": CoverageConfig,
    "rewards": RewardConfig,
}

# fields that may be ranges [lo, hi], drawn per env at reset
RANDOMISABLE: dict[str, tuple[str, ...]] = {
    "arm": ("youngs_modulus", "damping"),
    "tendons": ("stiffness",),
    "object": ("radius", "height", "mass", "friction", "ground_friction"),
}

ROUTINGS = ("helix", "straight", "finger")
SHAPES = ("cylinder", "box", "bottle", "spheres", "capsule")

# (lower bound, strictly greater?) per positive field; checked after parsing
_POSITIVE = {
    "arm": ("length", "radius", "density", "youngs_modulus", "base_height"),
    "tendons": ("offset", "stiffness", "max_pull", "speed", "friction_length"),
    "base": ("speed", "settling_time", "integral_pole_ratio"),
    "object": ("radius", "height", "mass"),
    "task": ("control_hz", "dt", "task_time", "lift_height", "lift_time", "settle_time"),
}


def _number(where: str, value: Any) -> float:
    if isinstance(value, str):
        # YAML 1.1 (PyYAML) reads 1.0e6 without a sign in the exponent as a string
        try:
            value = float(value)
        except ValueError:
            raise InputError(f"{where}: expected a number, got {value!r}") from None
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise InputError(f"{where}: expected a number, got {value!r}")
    if not math.isfinite(value):
        raise InputError(f"{where}: must be finite, got {value!r}")
    return float(value)


def _convert(section: str, name: str, default: Any, value: Any) -> Any:
    """Check and convert one YAML value against the field's default type."""
    where = f"{section}.{name}"
    if name in RANDOMISABLE.get(section, ()) and isinstance(value, (list, tuple)):
        if len(value) != 2:
            raise InputError(f"{where}: a range is [lo, hi], got {value!r}")
        lo, hi = (_number(where, v) for v in value)
        if lo > hi:
            raise InputError(f"{where}: range [lo, hi] needs lo <= hi, got {value!r}")
        return (lo, hi)
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise InputError(f"{where}: expected true or false, got {value!r}")
        return value
    if isinstance(default, int):
        if isinstance(value, bool) or not isinstance(value, int):
            raise InputError(f"{where}: expected an integer, got {value!r}")
        return value
    if isinstance(default, float):
        return _number(where, value)
    if isinstance(default, str):
        if not isinstance(value, str):
            raise InputError(f"{where}: expected a string, got {value!r}")
        return value
    if isinstance(default, tuple):
        if not isinstance(value, (list, tuple)) or len(value) != len(default):
            raise InputError(f"{where}: expected a list of {len(default)} numbers, got {value!r}")
        return tuple(_number(where, v) for v in value)
    raise InputError(f"{where}: unsupported value {value!r}")  # pragma: no cover


def _section(name: str, cls: type, data: Any) -> Any:
    if data is None:
        return cls()
    if not isinstance(data, dict):
        raise InputError(f"{name}: expected a mapping of keys, got {data!r}")
    fields = {f.name: f for f in dataclasses.fields(cls)}
    defaults = cls()
    kwargs = {}
    for key, value in data.items():
        if key not in fields:
            raise InputError(f"unknown key {name}.{key}; allowed: {', '.join(sorted(fields))}")
        kwargs[key] = _convert(name, key, getattr(defaults, key), value)
    return cls(**kwargs)


def _validate(cfg: ArmEnvConfig) -> None:
    for section, names in _POSITIVE.items():
        sub = getattr(cfg, section)
        for name in names:
            lo, _ = _as_range(getattr(sub, name))
            if lo <= 0.0:
                raise InputError(f"{section}.{name}: must be > 0, got {getattr(sub, name)!r}")
    if cfg.arm.n_elem < 4:
        raise InputError(f"arm.n_elem: need at least 4 elements, got {cfg.arm.n_elem}")
    if cfg.tendons.routing not in ROUTINGS:
        raise InputError(
            f"tendons.routing: {cfg.tendons.routing!r}; allowed: {', '.join(ROUTINGS)}"
        )
    if cfg.object.shape not in SHAPES:
        raise InputError(f"object.shape: {cfg.object.shape!r}; allowed: {', '.join(SHAPES)}")
    if cfg.tendons.stall_tension < 0.0:
        raise InputError(
            f"tendons.stall_tension: must be >= 0 (0: no limit), got {cfg.tendons.stall_tension}"
        )
    if not 0.0 <= cfg.tendons.start < 1.0:
        raise InputError(f"tendons.start: must be in [0, 1), got {cfg.tendons.start}")
    if cfg.tendons.routing == "finger" and not cfg.tendons.start < cfg.tendons.split < 1.0:
        raise InputError(
            f"tendons.split: the finger routing needs start < split < 1, got {cfg.tendons.split}"
        )
    if cfg.tendons.friction < 0.0:
        raise InputError(f"tendons.friction: must be >= 0, got {cfg.tendons.friction}")
    if cfg.tendons.offset >= cfg.arm.radius:
        raise InputError("tendons.offset: must be smaller than arm.radius (inside the arm)")
    for f in cfg.sensors.imu_fractions:
        if not 0.0 <= f <= 1.0:
            raise InputError(f"sensors.imu_fractions: each in [0, 1], got {f}")
    if list(cfg.sensors.imu_fractions) != sorted(cfg.sensors.imu_fractions):
        raise InputError("sensors.imu_fractions: must be ordered base to tip")
    for section, name in (
        ("base", "workspace_x"),
        ("base", "workspace_y"),
        ("object", "region_x"),
        ("object", "region_y"),
    ):
        lo, hi = getattr(getattr(cfg, section), name)
        if lo >= hi:
            raise InputError(f"{section}.{name}: needs lo < hi, got {[lo, hi]}")
    if not 0.0 < cfg.base.overshoot < 1.0:
        raise InputError(f"base.overshoot: must be in (0, 1), got {cfg.base.overshoot}")
    task = cfg.task
    if abs(task.substeps * task.dt * task.control_hz - 1.0) > 1e-6:
        raise InputError(
            "task.control_hz: 1 / (control_hz * dt) must be an integer number of substeps"
        )
    if task.samples_per_step < 1 or task.substeps % task.samples_per_step:
        raise InputError(
            f"task.samples_per_step: must divide the {task.substeps} substeps of a control step"
        )
    if task.hold_time < 0.0:
        raise InputError("task.hold_time: must be >= 0")
    if task.encounter_force < 0.0:
        raise InputError(
            f"task.encounter_force: must be >= 0 (0: the first contact), got {task.encounter_force}"
        )
    if cfg.coverage.cells < 1:
        raise InputError("coverage.cells: must be >= 1")


def from_dict(data: dict | None) -> ArmEnvConfig:
    """Build and validate a config from a nested mapping (missing keys take the defaults).

    Raises:
      InputError: an unknown section or key, a wrong type, or a value out of range.
    """
    data = dict(data or {})
    for key in data:
        if key not in SECTIONS:
            raise InputError(f"unknown key {key}; allowed: {', '.join(SECTIONS)}")
    cfg = ArmEnvConfig(
        **{name: _section(name, cls, data.get(name)) for name, cls in SECTIONS.items()}
    )
    _validate(cfg)
    return cfg


def load(path: str | Path) -> ArmEnvConfig:
    """Load an arm config from a YAML file.

    Raises:
      InputError: the file is missing or not YAML, or its content is invalid (see from_dict).
    """
    import yaml

    from jaxiil.yamlio import Loader as YamlLoader

    path = Path(path)
    try:
        text = path.read_text()
    except OSError as err:
        raise InputError(f"cannot read arm config {path}: {err.strerror}") from None
    try:
        data = yaml.load(text, Loader=YamlLoader)
    except yaml.YAMLError as err:
        raise InputError(f"{path}: not valid YAML: {err}") from None
    if data is not None and not isinstance(data, dict):
        raise InputError(f"{path}: expected a mapping of sections")
    return from_dict(data)


def merge(cfg_dict: dict, overrides: dict) -> dict:
    """Nested update of a config mapping by another (used for env options and tests)."""
    out = {k: dict(v) if isinstance(v, dict) else v for k, v in cfg_dict.items()}
    for key, value in overrides.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = {**out[key], **value}
        else:
            out[key] = value
    return out


def to_dict(cfg: ArmEnvConfig) -> dict:
    """The config as a plain nested mapping (ranges as lists), e.g. for trial-log metadata."""

    def plain(v):
        return list(v) if isinstance(v, tuple) else v

    return {
        name: {k: plain(v) for k, v in dataclasses.asdict(getattr(cfg, name)).items()}
        for name in SECTIONS
    }
