"""The rod scenario file (DESIGN.md, "Rod scenario file"): parse, validate, build, run.

Every mistake in a scenario is reported as an `InputError` naming the key and what is allowed,
before any simulation starts; that includes a substep beyond the rod's stable limit, which
an explicit integrator would otherwise turn into a silent blow-up.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from jaxiil.errors import InputError
from jaxiil.yamlio import load_file

BOUNDARIES = ("clamped", "clamped_rigid", "free")
LOAD_KINDS = ("tip_force", "tip_torque")
OBSTACLE_KINDS = ("cylinder", "plane")


@dataclasses.dataclass(frozen=True)
class RodSpec:
    n_elem: int
    length: float
    radius: float
    density: float
    youngs_modulus: float
    shear_modulus: float
    base: tuple[float, float, float]
    direction: tuple[float, float, float]
    normal: tuple[float, float, float]


@dataclasses.dataclass(frozen=True)
class SimSpec:
    dt: float
    duration: float
    save_every: int
    gravity: tuple[float, float, float]
    damping: float

    @property
    def n_substeps(self) -> int:
        return int(round(self.duration / self.dt))

    @property
    def n_saves(self) -> int:
        return self.n_substeps // self.save_every


@dataclasses.dataclass(frozen=True)
class Scenario:
    rod: RodSpec
    sim: SimSpec
    boundary: str
    loads: tuple[dict, ...]
    obstacles: tuple[dict, ...]
    contact: dict


def _check_keys(section: Mapping, where: str, required: set[str], optional: set[str]) -> None:
    if not isinstance(section, Mapping):
        raise InputError(f"{where} must be a mapping, got {type(section).__name__}")
    unknown = set(section) - required - optional
    if unknown:
        allowed = ", ".join(sorted(required | optional))
        raise InputError(f"unknown key {where}.{sorted(unknown)[0]} (allowed: {allowed})")
    missing = required - set(section)
    if missing:
        raise InputError(f"missing key {where}.{sorted(missing)[0]}")


def _number(section, key, where, default=None, positive=False, nonnegative=False, integer=False):
    value = section.get(key, default)
    name = f"{where}.{key}"
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise InputError(f"{name} must be a number, got {value!r}")
    if integer and (not float(value).is_integer()):
        raise InputError(f"{name} must be an integer, got {value!r}")
    if not math.isfinite(value):
        raise InputError(f"{name} must be finite, got {value!r}")
    if positive and value <= 0:
        raise InputError(f"{name} must be > 0, got {value!r}")
    if nonnegative and value < 0:
        raise InputError(f"{name} must be >= 0, got {value!r}")
    return int(value) if integer else float(value)


def _vector(section, key, where, default=None, unit=False):
    value = section.get(key, default)
    name = f"{where}.{key}"
    if (
        not isinstance(value, list | tuple)
        or len(value) != 3
        or any(isinstance(v, bool) or not isinstance(v, int | float) for v in value)
    ):
        raise InputError(f"{name} must be a list of 3 numbers, got {value!r}")
    vec = tuple(float(v) for v in value)
    if not all(math.isfinite(v) for v in vec):
        raise InputError(f"{name} must be finite, got {value!r}")
    if unit and math.hypot(*vec) < 1e-12:
        raise InputError(f"{name} must be a nonzero vector")
    return vec


def parse_scenario(data: Any) -> Scenario:
    """Validate a scenario mapping (the YAML's content) and return a `Scenario`."""
    _check_keys(data, "scenario", {"rod", "sim"}, {"boundary", "loads", "obstacles", "contact"})
    r = data["rod"]
    _check_keys(
        r,
        "rod",
        {"n_elem", "length", "radius", "density", "youngs_modulus"},
        {"shear_modulus", "base", "direction", "normal"},
    )
    E = _number(r, "youngs_modulus", "rod", positive=True)
    n_elem = _number(r, "n_elem", "rod", positive=True, integer=True)
    if n_elem < 2:
        raise InputError(f"rod.n_elem must be >= 2, got {n_elem}")
    rod = RodSpec(
        n_elem=n_elem,
        length=_number(r, "length", "rod", positive=True),
        radius=_number(r, "radius", "rod", positive=True),
        density=_number(r, "density", "rod", positive=True),
        youngs_modulus=E,
        # Poisson ratio 0.5 (an incompressible elastomer) when not given: G = E / 3
        shear_modulus=_number(r, "shear_modulus", "rod", default=E / 3.0, positive=True),
        base=_vector(r, "base", "rod", default=[0.0, 0.0, 0.0]),
        direction=_vector(r, "direction", "rod", default=[0.0, 0.0, -1.0], unit=True),
        normal=_vector(r, "normal", "rod", default=[1.0, 0.0, 0.0], unit=True),
    )
    d, n = np.asarray(rod.direction), np.asarray(rod.normal)
    if np.linalg.norm(np.cross(d, n)) < 1e-6 * np.linalg.norm(d) * np.linalg.norm(n):
        raise InputError("rod.normal must not be parallel to rod.direction")
    s = data["sim"]
    _check_keys(s, "sim", {"dt", "duration"}, {"save_every", "gravity", "damping"})
    sim = SimSpec(
        dt=_number(s, "dt", "sim", positive=True),
        duration=_number(s, "duration", "sim", positive=True),
        save_every=_number(s, "save_every", "sim", default=100, positive=True, integer=True),
        gravity=_vector(s, "gravity", "sim", default=[0.0, 0.0, -9.81]),
        damping=_number(s, "damping", "sim", default=0.0, nonnegative=True),
    )
    boundary = data.get("boundary", "clamped")
    if boundary not in BOUNDARIES:
        raise InputError(f"boundary must be one of {', '.join(BOUNDARIES)}, got {boundary!r}")
    loads = tuple(_parse_load(item, i) for i, item in enumerate(data.get("loads") or []))
    obstacles = tuple(
        _parse_obstacle(item, i) for i, item in enumerate(data.get("obstacles") or [])
    )
    contact = data.get("contact") or {}
    _check_keys(contact, "contact", set(), {"stiffness", "damping", "friction_damping"})
    contact = {k: _number(contact, k, "contact", positive=True) for k in contact}
    if contact.get("friction_damping", 0.5) > 1.0:
        raise InputError("contact.friction_damping must be in (0, 1] (a fraction of m / dt)")
    scenario = Scenario(rod, sim, boundary, loads, obstacles, contact)
    _check_stability(scenario)
    if sim.n_saves < 1:
        raise InputError(
            f"sim.duration ({sim.duration} s) must cover at least one sim.save_every "
            f"({sim.save_every} substeps of {sim.dt} s)"
        )
    return scenario


def _parse_load(item, i) -> dict:
    where = f"loads[{i}]"
    _check_keys(item, where, {"kind", "value"}, set())
    if item["kind"] not in LOAD_KINDS:
        raise InputError(
            f"{where}.kind must be one of {', '.join(LOAD_KINDS)}, got {item['kind']!r}"
        )
    return {"kind": item["kind"], "value": _vector(item, "value", where)}


def _parse_obstacle(item, i) -> dict:
    where = f"obstacles[{i}]"
    if not isinstance(item, Mapping) or item.get("kind") not in OBSTACLE_KINDS:
        kind = item.get("kind") if isinstance(item, Mapping) else item
        raise InputError(f"{where}.kind must be one of {', '.join(OBSTACLE_KINDS)}, got {kind!r}")
    if item["kind"] == "cylinder":
        _check_keys(item, where, {"kind", "center", "axis", "radius", "length"}, {"friction"})
        return {
            "kind": "cylinder",
            "center": _vector(item, "center", where),
            "axis": _vector(item, "axis", where, unit=True),
            "radius": _number(item, "radius", where, positive=True),
            "length": _number(item, "length", where, positive=True),
            "friction": _number(item, "friction", where, default=0.0, nonnegative=True),
        }
    _check_keys(item, where, {"kind", "point", "normal"}, {"friction"})
    return {
        "kind": "plane",
        "point": _vector(item, "point", where),
        "normal": _vector(item, "normal", where, unit=True),
        "friction": _number(item, "friction", where, default=0.0, nonnegative=True),
    }


def load_scenario(path: str) -> Scenario:
    """Read and validate a scenario YAML file."""
    data = load_file(path)
    if data is None:
        raise InputError(f"{path} is empty")
    return parse_scenario(data)


def build(scenario: Scenario, dtype=None):
    """The `Scene` and initial `RodState` of a scenario (one rod)."""
    import jax.numpy as jnp

    from jaxiil.rod.boundary import base_at_rest
    from jaxiil.rod.geometry import straight_rod
    from jaxiil.rod.loads import tip_loads
    from jaxiil.rod.step import Scene
    from jaxiil.rod.types import ContactParams, Cylinders, Planes, default_contact

    r, s = scenario.rod, scenario.sim
    params, state = straight_rod(
        r.n_elem,
        r.length,
        r.radius,
        r.density,
        r.youngs_modulus,
        r.shear_modulus,
        base=r.base,
        direction=r.direction,
        normal=r.normal,
        damping=s.damping,
        gravity=s.gravity,
        dtype=dtype,
    )
    force = torque = None
    for load in scenario.loads:
        if load["kind"] == "tip_force":
            force = np.add(force if force is not None else 0.0, load["value"])
        else:
            torque = np.add(torque if torque is not None else 0.0, load["value"])
    dtype = state.x.dtype

    def stack(key, items):
        return jnp.asarray(np.array([o[key] for o in items], dtype=float).T, dtype)

    def unit(vectors):
        return vectors / jnp.linalg.norm(vectors, axis=0, keepdims=True)

    cyls = [o for o in scenario.obstacles if o["kind"] == "cylinder"]
    plns = [o for o in scenario.obstacles if o["kind"] == "plane"]
    cylinders = planes = None
    if cyls:
        k = len(cyls)
        cylinders = Cylinders(
            center=stack("center", cyls),
            axis=unit(stack("axis", cyls)),
            radius=stack("radius", cyls),
            half_length=0.5 * stack("length", cyls),
            friction=stack("friction", cyls),
            velocity=jnp.zeros((3, k), dtype),
            omega=jnp.zeros((3, k), dtype),
        )
    if plns:
        planes = Planes(
            point=stack("point", plns),
            normal=unit(stack("normal", plns)),
            friction=stack("friction", plns),
        )
    contact = default_contact()
    if scenario.contact:
        contact = ContactParams(
            **{
                f.name: jnp.asarray(scenario.contact.get(f.name, getattr(contact, f.name)), dtype)
                for f in dataclasses.fields(ContactParams)
            }
        )
    scene = Scene(
        params=params,
        dt=jnp.asarray(s.dt, dtype),
        base=None if scenario.boundary == "free" else base_at_rest(state),
        loads=tip_loads(state, force=force, torque=torque),
        cylinders=cylinders,
        planes=planes,
        contact=contact if (cylinders is not None or planes is not None) else None,
        rigid_clamp=scenario.boundary == "clamped_rigid",
    )
    return scene, state


def _check_stability(scenario: Scenario) -> None:
    from jaxiil.rod.stability import stable_dt

    scene, _ = build(scenario)
    limit = stable_dt(scene.params, scene.contact)
    if scenario.sim.dt > limit:
        raise InputError(
            f"sim.dt = {scenario.sim.dt:g} s is beyond the stable limit of this rod "
            f"({limit:.3g} s for n_elem = {scenario.rod.n_elem}, length {scenario.rod.length} m, "
            f"E = {scenario.rod.youngs_modulus:g} Pa); use sim.dt <= {limit:.2g} or fewer elements"
        )
