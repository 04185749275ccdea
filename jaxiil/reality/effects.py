"""The library of unmodelled effects: names, units, ranges, parsing, and their resolved form.

Each effect has one scalar magnitude (its unit and meaning in `SPECS` and docs/reality.md);
zero is the nominal simulator exactly. Effects compose: an `EffectSet` maps names to
magnitudes plus a seed, from which the effects draw what a scalar does not fix (the axis of
each IMU's mounting error, the direction of a pre-curvature, the gyro biases' directions, the
sensor noise). `resolve` turns an `EffectSet` into `EffectParams`, the pytree the reality model
runs on; the diagnosis builds `EffectParams` directly when it fits more than a scalar (a full
mounting rotation per sensor, a bias vector per gyro, a curvature vector).

Command line: `NAME=VALUE,NAME=VALUE` (`parse_effects`). YAML (`effects_from_yaml`):

    seed: 3                                  # optional: what the effects draw (axes, noise)
    effects:
      imu_misalignment: 4.0                  # the scalar form, or a mapping:
      precurvature: {magnitude: 0.8, direction_deg: 30.0}
      imu_filter: {magnitude: 0.5, beta: 0.05, noise: 1.0}
      imu_misalignment: {magnitude: 4.0, axes: [[0, 0, 1], [1, 0, 0], [0, 1, 0], [1, 1, 0]]}
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from jaxiil.errors import InputError

N_IMU = 4


@dataclass(frozen=True)
class EffectSpec:
    """What one effect is and the values it accepts.

    Attributes:
      name: the command-line name.
      kind: "sensing" (acts on the IMU streams), "actuation" (on the commands or the drive
        train), or "body" (the arm's mechanics; re-settles its rest state).
      unit: unit of the magnitude.
      meaning: one sentence: what the magnitude is.
      plausible: (lo, hi) a real arm would plausibly show.
      allowed: (lo, hi) accepted, inclusive.
      differentiable: whether the fit may take gradients through the simulator in it.
      simulated: whether the fit must re-run the physics (False: post-processing of the
        nominal replay's IMU streams).
    """

    name: str
    kind: str
    unit: str
    meaning: str
    plausible: tuple[float, float]
    allowed: tuple[float, float]
    differentiable: bool
    simulated: bool


SPECS: dict[str, EffectSpec] = {
    s.name: s
    for s in (
        EffectSpec(
            "imu_misalignment",
            "sensing",
            "deg",
            "each IMU is glued rotated by this angle about its own random axis (seeded)",
            (0.0, 8.0),
            (0.0, 45.0),
            False,
            False,
        ),
        EffectSpec(
            "imu_filter",
            "sensing",
            "deg/s",
            "orientation from a Madgwick filter (beta 0.05, the sample rate) on the raw "
            "accelerometer and gyroscope with datasheet noise and a residual gyro bias of this "
            "size per sensor (random direction, seeded), instead of exact frames",
            (0.0, 2.0),
            (0.0, 20.0),
            False,
            False,
        ),
        EffectSpec(
            "sensor_latency",
            "sensing",
            "ms",
            "the orientation stream arrives this late (interpolated between IMU samples)",
            (0.0, 150.0),
            (0.0, 400.0),
            False,
            False,
        ),
        EffectSpec(
            "tendon_friction",
            "actuation",
            "1",
            "capstan coefficient mu of both tendon channels: dT/dtheta = -mu sigma T, sigma "
            "the local sliding direction, with hysteresis between reeling in and paying out",
            (0.0, 0.3),
            (0.0, 1.0),
            True,
            True,
        ),
        EffectSpec(
            "tendon_slack",
            "actuation",
            "mm",
            "each tendon is this much longer than nominal, and its servo has a backlash band of "
            "this width (spool travel that does not move the tendon after a reversal)",
            (0.0, 5.0),
            (0.0, 20.0),
            True,
            True,
        ),
        EffectSpec(
            "actuator_latency",
            "actuation",
            "ms",
            "the tendon commands reach the servos this late (fractions of a control step blend "
            "the two commands)",
            (0.0, 150.0),
            (0.0, 400.0),
            True,
            True,
        ),
        EffectSpec(
            "base_lag",
            "actuation",
            "s",
            "the base tracks its target slower: its PID is re-designed for a settling time "
            "this much longer than nominal (same overshoot)",
            (0.0, 0.8),
            (0.0, 3.0),
            True,
            True,
        ),
        EffectSpec(
            "stiffness",
            "body",
            "1",
            "relative change of the Young's and shear moduli: E_real = (1 + value) E_nominal",
            (-0.4, 0.6),
            (-0.8, 3.0),
            True,
            True,
        ),
        EffectSpec(
            "damping",
            "body",
            "1",
            "relative change of the damping rate: nu_real = (1 + value) nu_nominal",
            (-0.6, 2.0),
            (-0.95, 10.0),
            True,
            True,
        ),
        EffectSpec(
            "precurvature",
            "body",
            "1/m",
            "uniform rest curvature from fabrication, bending about a direction in the "
            "cross-section (seeded)",
            (0.0, 1.5),
            (0.0, 5.0),
            True,
            True,
        ),
        EffectSpec(
            "imu_mass",
            "body",
            "g",
            "mass of each IMU (chip, board, cable) added at its element",
            (0.0, 8.0),
            (0.0, 50.0),
            True,
            True,
        ),
    )
}

NAMES: tuple[str, ...] = tuple(SPECS)
KINDS = ("sensing", "actuation", "body")

# Madgwick gain of the deploy path (jaxiil.deploy.madgwick.DEFAULT_BETA)
DEFAULT_BETA = 0.05


def check_magnitude(name: str, value: float) -> float:
    """A magnitude checked against its effect's allowed range.

    Raises:
      InputError: unknown name (the known ones listed), non-finite or out-of-range value.
    """
    if name not in SPECS:
        raise InputError(f"unknown effect {name!r}; known effects: {', '.join(NAMES)}")
    spec = SPECS[name]
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise InputError(f"effect {name}: magnitude must be a number, got {value!r}") from None
    lo, hi = spec.allowed
    if not math.isfinite(value) or not lo <= value <= hi:
        raise InputError(
            f"effect {name}: magnitude {value:g} {spec.unit} is outside its allowed range "
            f"[{lo:g}, {hi:g}] {spec.unit}"
        )
    return value


@dataclass(frozen=True)
class EffectSet:
    """Effects with their magnitudes, a seed, and any richer YAML options.

    Attributes:
      magnitudes: name -> magnitude (each checked); absent names are off (zero).
      seed: what the effects draw from (axes, directions, noise).
      options: name -> extra options of the YAML form (see the module docstring).
    """

    magnitudes: dict[str, float] = field(default_factory=dict)
    seed: int = 0
    options: dict[str, dict] = field(default_factory=dict)

    def __post_init__(self):
        for name, value in self.magnitudes.items():
            check_magnitude(name, value)

    def active(self) -> tuple[str, ...]:
        """Names with a non-zero magnitude, in library order."""
        return tuple(n for n in NAMES if self.magnitudes.get(n, 0.0) != 0.0)

    def to_meta(self) -> dict:
        """JSON-able record for a trial log's meta."""
        return {
            "magnitudes": {n: float(v) for n, v in self.magnitudes.items()},
            "seed": int(self.seed),
            "options": self.options,
        }

    def describe(self) -> str:
        """`name=value unit, ...` or `none`."""
        parts = [f"{n}={self.magnitudes[n]:g} {SPECS[n].unit}" for n in self.active()]
        return ", ".join(parts) if parts else "none"


def parse_effects(text: str | None, seed: int = 0) -> EffectSet:
    """Parse `NAME=VALUE,NAME=VALUE` (empty or "none": no effect).

    Raises:
      InputError: a malformed item, an unknown name or an out-of-range value, named.
    """
    magnitudes: dict[str, float] = {}
    text = (text or "").strip()
    if text and text.lower() != "none":
        for item in text.split(","):
            item = item.strip()
            if not item:
                continue
            if "=" not in item:
                raise InputError(
                    f"effects: {item!r} is not NAME=VALUE; known effects: {', '.join(NAMES)}"
                )
            name, value = (s.strip() for s in item.split("=", 1))
            if name in magnitudes:
                raise InputError(f"effects: {name} is given twice")
            magnitudes[name] = check_magnitude(name, value)
    return EffectSet(magnitudes=magnitudes, seed=int(seed))


_OPTION_KEYS = {
    "imu_misalignment": {"axes"},
    "imu_filter": {"beta", "noise"},
    "precurvature": {"direction_deg"},
}


def effects_from_dict(data: Any, seed: int | None = None) -> EffectSet:
    """The YAML form (module docstring) as an EffectSet; `seed` overrides the file's."""
    if not isinstance(data, dict):
        raise InputError("effects file: expected a mapping with an `effects:` key")
    unknown = set(data) - {"effects", "seed"}
    if unknown:
        raise InputError(f"effects file: unknown key {sorted(unknown)[0]}; allowed: effects, seed")
    body = data.get("effects") or {}
    if not isinstance(body, dict):
        raise InputError("effects file: `effects` must map names to magnitudes")
    magnitudes, options = {}, {}
    for name, value in body.items():
        if isinstance(value, dict):
            if "magnitude" not in value:
                raise InputError(f"effects file: {name}: a mapping needs `magnitude`")
            extra = {k: v for k, v in value.items() if k != "magnitude"}
            allowed = _OPTION_KEYS.get(name, set())
            for key in extra:
                if key not in allowed:
                    raise InputError(
                        f"effects file: {name}.{key} is unknown; allowed: magnitude"
                        + "".join(f", {k}" for k in sorted(allowed))
                    )
            if "axes" in extra:
                axes = np.asarray(extra["axes"], float)
                if axes.shape != (N_IMU, 3) or np.any(np.linalg.norm(axes, axis=1) < 1e-9):
                    raise InputError(f"effects file: {name}.axes must be 4 non-zero 3-vectors")
                extra["axes"] = axes.tolist()
            for key in ("beta", "noise", "direction_deg"):
                if key in extra:
                    v = extra[key]
                    number = not isinstance(v, bool) and isinstance(v, (int, float))
                    if not number or (v < 0 and key != "direction_deg"):
                        raise InputError(f"effects file: {name}.{key} must be a number >= 0")
                    extra[key] = float(v)
            magnitudes[name] = check_magnitude(name, value["magnitude"])
            options[name] = extra
        else:
            magnitudes[name] = check_magnitude(name, value)
    file_seed = data.get("seed", 0)
    if isinstance(file_seed, bool) or not isinstance(file_seed, int):
        raise InputError(f"effects file: seed must be an integer, got {file_seed!r}")
    return EffectSet(magnitudes, int(file_seed if seed is None else seed), options)


def effects_from_yaml(path: str | Path, seed: int | None = None) -> EffectSet:
    """Load the YAML form of an effect set."""
    import yaml

    from jaxiil.yamlio import Loader

    path = Path(path)
    try:
        data = yaml.load(path.read_text(), Loader=Loader)
    except OSError as err:
        raise InputError(f"effects file {path}: {err.strerror}") from None
    except yaml.YAMLError as err:
        raise InputError(f"effects file {path}: not valid YAML: {err}") from None
    return effects_from_dict(data, seed)


def effects_from_meta(meta: dict) -> EffectSet:
    """The EffectSet recorded in a reality-model log's meta (`EffectSet.to_meta`)."""
    rec = meta.get("effects") or {}
    return EffectSet(
        {k: float(v) for k, v in (rec.get("magnitudes") or {}).items()},
        int(rec.get("seed", 0)),
        dict(rec.get("options") or {}),
    )
