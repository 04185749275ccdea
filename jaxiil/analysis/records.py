"""The episode-record schema that every analysis reads.

`EpisodeRecords` holds E recorded episodes of up to K control steps each, as plain numpy arrays
padded to a common length K. Episodes may be shorter than K: `valid[e, k]` is True for the steps
that happened, and it is a prefix (an episode's valid steps are ``0 .. length - 1``). Values in
padded steps are never read.

Per step (shape, dtype, meaning):
- `actions` (E, K, 4) float32: policy outputs in [-1, 1]: tendon 1, tendon 2, base x, base y.
- `obs` (E, K, 36) float32: four IMU rotation matrices, base to tip, each row-major.
- `latents` (E, K, H) float32: the actor's recurrent hidden state after step k (H = 0 for a
  policy without one, e.g. an MLP or a raster scan).
- `phase` (E, K) int8: 0 before the first contact with the object, 1 from that step on.
- `contact_force` (E, K, n_elem) float32: magnitude of the object's contact force on each arm
  element, newtons.
- `positions` (E, K, n_elem + 1, 3) float32: arm node positions, base to tip, world frame, metres.
- `tip_xy`, `base_xy` (E, K, 2) float32: horizontal positions of the arm tip and base, metres.
- `wrap_angle` (E, K) float32: signed angle the arm wraps around the object, radians,
  counter-clockwise positive seen from above (the grasp progress).
- `coverage` (E, K) float32: fraction of workspace cells visited so far, as the environment
  reports it.
- `valid` (E, K) bool: the step happened (a prefix mask).

Per episode:
- `object_xy` (E, 2) float32: horizontal position of the object's centre, metres.
- `encounter_step` (E,) int32: index of the first step with contact, -1 if never touched.
- `encounter_location` (E,) float32: arc-length fraction (0 base, 1 tip) of the first contact,
  NaN if none.
- `wrapped` (E,) bool: the arm wrapped the object after the encounter.
- `success` (E,) bool: the object stayed wrapped through the lift.

`meta` keys: `policy` (str, e.g. "IIP", "MLP", "RNN", "raster"), `object` (str),
`checkpoint_step` (int or null), `control_hz` (float, control steps per second) and
`workspace` ([x_min, x_max, y_min, y_max], metres, the reachable region the objects are placed
in). Any other JSON-serialisable keys (object radius and mass, seed, config) are kept as given.

Consistency that the validator enforces (each named in its error): `phase` is exactly 0 before
`encounter_step` and 1 from it on; `encounter_location` is NaN exactly where there is no
encounter; a wrap needs an encounter and a success needs a wrap.

On disk a record set is one `.npz` (no pickles): one array per field, named as above, and
`meta` as a 0-d unicode array holding JSON.
"""

from __future__ import annotations

import dataclasses
import json
import os
from collections.abc import Sequence
from typing import Any

import numpy as np

from jaxiil.atomic import atomic_open
from jaxiil.errors import InputError

ACTION_DIM = 4
OBS_DIM = 36
ACTION_NAMES = ("tendon 1", "tendon 2", "base x", "base y")
REQUIRED_META = ("policy", "object", "checkpoint_step", "control_hz", "workspace")

# field -> (shape template, dtype); letters are sizes shared across fields
_STEP_FIELDS: dict[str, tuple[tuple[str | int, ...], Any]] = {
    "actions": (("E", "K", ACTION_DIM), np.float32),
    "obs": (("E", "K", OBS_DIM), np.float32),
    "latents": (("E", "K", "H"), np.float32),
    "phase": (("E", "K"), np.int8),
    "contact_force": (("E", "K", "n_elem"), np.float32),
    "positions": (("E", "K", "n_nodes", 3), np.float32),
    "tip_xy": (("E", "K", 2), np.float32),
    "base_xy": (("E", "K", 2), np.float32),
    "wrap_angle": (("E", "K"), np.float32),
    "coverage": (("E", "K"), np.float32),
    "valid": (("E", "K"), np.bool_),
}
_EPISODE_FIELDS: dict[str, tuple[tuple[str | int, ...], Any]] = {
    "object_xy": (("E", 2), np.float32),
    "encounter_step": (("E",), np.int32),
    "encounter_location": (("E",), np.float32),
    "wrapped": (("E",), np.bool_),
    "success": (("E",), np.bool_),
}
FIELDS = {**_STEP_FIELDS, **_EPISODE_FIELDS}


@dataclasses.dataclass(frozen=True, eq=False)
class EpisodeRecords:
    """E recorded episodes, padded to K steps; see the module docstring for every field.

    Construction validates shapes, dtypes, finiteness and consistency and raises
    `jaxiil.errors.InputError` naming the field and the fault, so an `EpisodeRecords` that
    exists is always well formed.
    """

    actions: np.ndarray
    obs: np.ndarray
    latents: np.ndarray
    phase: np.ndarray
    contact_force: np.ndarray
    positions: np.ndarray
    tip_xy: np.ndarray
    base_xy: np.ndarray
    wrap_angle: np.ndarray
    coverage: np.ndarray
    valid: np.ndarray
    object_xy: np.ndarray
    encounter_step: np.ndarray
    encounter_location: np.ndarray
    wrapped: np.ndarray
    success: np.ndarray
    meta: dict

    def __post_init__(self) -> None:
        for name in FIELDS:
            object.__setattr__(self, name, _coerce(name, getattr(self, name)))
        object.__setattr__(self, "meta", _check_meta(self.meta))
        _check_shapes(self)
        _check_values(self)

    @property
    def n_episodes(self) -> int:
        return int(self.actions.shape[0])

    @property
    def n_steps(self) -> int:
        """K, the padded length."""
        return int(self.actions.shape[1])

    @property
    def lengths(self) -> np.ndarray:
        """(E,) int: number of valid steps of each episode."""
        return self.valid.sum(axis=1).astype(np.int64)

    @property
    def encountered(self) -> np.ndarray:
        """(E,) bool: the object was touched."""
        return self.encounter_step >= 0

    @property
    def n_elem(self) -> int:
        return int(self.contact_force.shape[2])

    @property
    def latent_dim(self) -> int:
        return int(self.latents.shape[2])

    @property
    def dt(self) -> float:
        """Seconds per control step."""
        return 1.0 / float(self.meta["control_hz"])

    @property
    def workspace(self) -> tuple[float, float, float, float]:
        """(x_min, x_max, y_min, y_max) in metres."""
        return tuple(float(v) for v in self.meta["workspace"])  # type: ignore[return-value]

    def subset(self, index: np.ndarray | Sequence[int]) -> EpisodeRecords:
        """The episodes selected by `index` (integer indices or an (E,) boolean mask)."""
        index = np.asarray(index)
        fields = {name: getattr(self, name)[index] for name in FIELDS}
        return EpisodeRecords(**fields, meta=dict(self.meta))

    def to_arrays(self) -> dict[str, np.ndarray]:
        """Every field as an array, `meta` as a 0-d JSON string (the `.npz` layout)."""
        out = {name: getattr(self, name) for name in FIELDS}
        out["meta"] = np.array(json.dumps(self.meta, sort_keys=True))
        return out


def concatenate(parts: Sequence[EpisodeRecords], meta: dict | None = None) -> EpisodeRecords:
    """Join record sets along the episode axis, padding every part to the longest K.

    Args:
      parts: record sets with the same latent size, element count and node count.
      meta: the joined set's meta; by default the first part's.

    Returns:
      One `EpisodeRecords` with sum(E_i) episodes.
    """
    if not parts:
        raise InputError("concatenate: no record sets given")
    # joining different policies, objects or workspaces would silently mislabel episodes
    for key in ("policy", "object", "control_hz", "workspace", "checkpoint_step"):
        values = {json.dumps(p.meta[key]) for p in parts}
        if len(values) > 1:
            raise InputError(
                f"concatenate: the record sets differ in meta.{key} ({', '.join(sorted(values))})"
            )
    k_max = max(p.n_steps for p in parts)
    fields = {}
    for name in FIELDS:
        arrays = []
        for p in parts:
            a = getattr(p, name)
            if name in _STEP_FIELDS and a.shape[1] < k_max:
                pad = [(0, 0)] * a.ndim
                pad[1] = (0, k_max - a.shape[1])
                a = np.pad(a, pad)
            arrays.append(a)
        try:
            fields[name] = np.concatenate(arrays, axis=0)
        except ValueError as err:
            raise InputError(f"concatenate: field {name!r} has mismatched sizes: {err}") from None
    return EpisodeRecords(**fields, meta=dict(meta if meta is not None else parts[0].meta))


def save_records(records: EpisodeRecords, path: str | os.PathLike) -> None:
    """Write `records` to `path` (.npz) atomically: a reader never sees a half-written file."""
    with atomic_open(path, "wb") as f:
        np.savez_compressed(f, **records.to_arrays())


def load_records(path: str | os.PathLike) -> EpisodeRecords:
    """Read and validate a record set written by `save_records` (or by anyone following the schema).

    Raises:
      InputError: the file is missing or unreadable, a key is missing or unknown, or a field
        has the wrong shape, dtype, range or consistency; the message names the file and key.
    """
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise InputError(f"{path}: no such episode-record file")
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {key: data[key] for key in data.files}
    except (OSError, ValueError) as err:
        raise InputError(f"{path}: not a readable .npz episode-record file ({err})") from None
    missing = [k for k in (*FIELDS, "meta") if k not in arrays]
    if missing:
        raise InputError(f"{path}: missing key(s) {', '.join(missing)}")
    unknown = sorted(set(arrays) - set(FIELDS) - {"meta"})
    if unknown:
        raise InputError(f"{path}: unknown key(s) {', '.join(unknown)}")
    meta_raw = arrays.pop("meta")
    if meta_raw.shape != () or meta_raw.dtype.kind != "U":
        raise InputError(f"{path}: key 'meta' must be a 0-d unicode array holding JSON")
    try:
        meta = json.loads(str(meta_raw))
    except json.JSONDecodeError as err:
        raise InputError(f"{path}: key 'meta' is not valid JSON ({err})") from None
    try:
        return EpisodeRecords(**arrays, meta=meta)
    except InputError as err:
        raise InputError(f"{path}: {err}") from None


def _coerce(name: str, value: Any) -> np.ndarray:
    _, dtype = FIELDS[name]
    a = np.asarray(value)
    kind = np.dtype(dtype).kind
    # accept any numeric dtype that converts without losing meaning, refuse strings and objects
    if a.dtype.kind not in "biuf":
        raise InputError(f"{name}: expected a numeric array, got dtype {a.dtype}")
    if kind == "b" and a.dtype.kind not in "biu":
        raise InputError(f"{name}: expected booleans, got dtype {a.dtype}")
    if kind in "iu" and a.dtype.kind == "f":
        if a.size and not np.all(np.isfinite(a) & (a == np.round(a))):
            raise InputError(f"{name}: expected integers, got non-integer floats")
    if kind == "b" and a.size and not np.all((a == 0) | (a == 1)):
        raise InputError(f"{name}: expected booleans (0/1), got other values")
    return a.astype(dtype, copy=False)


def _check_meta(meta: Any) -> dict:
    if not isinstance(meta, dict):
        raise InputError(f"meta: expected a JSON object (dict), got {type(meta).__name__}")
    missing = [k for k in REQUIRED_META if k not in meta]
    if missing:
        raise InputError(f"meta: missing key(s) {', '.join(missing)}")
    for key in ("policy", "object"):
        if not isinstance(meta[key], str) or not meta[key]:
            raise InputError(f"meta.{key}: expected a non-empty string, got {meta[key]!r}")
    step = meta["checkpoint_step"]
    if step is not None and (isinstance(step, bool) or not isinstance(step, int) or step < 0):
        raise InputError(f"meta.checkpoint_step: expected a non-negative int or null, got {step!r}")
    hz = meta["control_hz"]
    if isinstance(hz, bool) or not isinstance(hz, int | float) or not np.isfinite(hz) or hz <= 0:
        raise InputError(f"meta.control_hz: expected a positive number, got {hz!r}")
    ws = meta["workspace"]
    if (
        not isinstance(ws, list | tuple)
        or len(ws) != 4
        or not all(isinstance(v, int | float) and np.isfinite(v) for v in ws)
        or not (ws[0] < ws[1] and ws[2] < ws[3])
    ):
        raise InputError(
            f"meta.workspace: expected [x_min, x_max, y_min, y_max] with x_min < x_max and "
            f"y_min < y_max, in metres, got {ws!r}"
        )
    try:
        json.dumps(meta)
    except (TypeError, ValueError) as err:
        raise InputError(f"meta: not JSON-serialisable ({err})") from None
    out = dict(meta)
    out["workspace"] = [float(v) for v in ws]
    return out


def _check_shapes(r: EpisodeRecords) -> None:
    sizes: dict[str, int] = {}
    for name, (template, _) in FIELDS.items():
        shape = getattr(r, name).shape
        if len(shape) != len(template):
            raise InputError(
                f"{name}: expected {len(template)} dimensions {_fmt(template)}, got shape {shape}"
            )
        for dim, (want, got) in enumerate(zip(template, shape, strict=True)):
            if isinstance(want, int):
                if got != want:
                    raise InputError(
                        f"{name}: expected shape {_fmt(template)} with size {want} on axis {dim}, "
                        f"got shape {shape}"
                    )
            elif sizes.setdefault(want, got) != got:
                raise InputError(
                    f"{name}: axis {dim} ({want}) has size {got} but other fields have "
                    f"{want} = {sizes[want]} (shape {shape})"
                )
    if sizes["E"] < 1 or sizes["K"] < 1:
        raise InputError(
            f"valid: need at least one episode and one step, got shape {r.valid.shape}"
        )
    if sizes["n_nodes"] != sizes["n_elem"] + 1:
        raise InputError(
            f"positions: expected n_elem + 1 = {sizes['n_elem'] + 1} nodes (contact_force has "
            f"{sizes['n_elem']} elements), got {sizes['n_nodes']}"
        )


def _check_values(r: EpisodeRecords) -> None:
    valid = r.valid
    lengths = valid.sum(axis=1)
    if np.any(lengths == 0):
        raise InputError(
            f"valid: episode(s) {_few(np.flatnonzero(lengths == 0))} have no valid step"
        )
    # a prefix mask: the valid steps of an episode are exactly 0 .. length - 1
    prefix = np.arange(r.n_steps)[None, :] < lengths[:, None]
    if np.any(valid != prefix):
        bad = np.flatnonzero(np.any(valid != prefix, axis=1))
        raise InputError(
            f"valid: episode(s) {_few(bad)} are not a prefix (a gap inside an episode)"
        )

    for name in _STEP_FIELDS:
        a = getattr(r, name)
        if name == "valid" or a.dtype.kind != "f":
            continue
        finite = np.isfinite(a[valid])
        if not np.all(finite):
            raise InputError(f"{name}: non-finite values in valid steps")
    for name in ("object_xy",):
        if not np.all(np.isfinite(getattr(r, name))):
            raise InputError(f"{name}: non-finite values")

    acts = r.actions[valid]
    if acts.size and np.max(np.abs(acts)) > 1.0 + 1e-5:
        raise InputError(f"actions: values outside [-1, 1] (max |a| = {np.max(np.abs(acts)):.4g})")
    if np.any(r.contact_force[valid] < 0):
        raise InputError("contact_force: negative magnitudes")
    cov = r.coverage[valid]
    if cov.size and (cov.min() < -1e-6 or cov.max() > 1 + 1e-6):
        raise InputError(
            f"coverage: values outside [0, 1] (min {cov.min():.4g}, max {cov.max():.4g})"
        )
    phase = r.phase[valid]
    if not np.all((phase == 0) | (phase == 1)):
        raise InputError("phase: values other than 0 and 1 in valid steps")

    enc = r.encounter_step
    if np.any(enc < -1) or np.any(enc >= lengths):
        bad = np.flatnonzero((enc < -1) | (enc >= lengths))
        raise InputError(
            f"encounter_step: episode(s) {_few(bad)} outside -1 .. length - 1 "
            f"(got {enc[bad[0]]}, length {lengths[bad[0]]})"
        )
    k = np.arange(r.n_steps)[None, :]
    expected_phase = ((enc[:, None] >= 0) & (k >= enc[:, None])).astype(np.int8)
    mismatch = np.any((r.phase != expected_phase) & valid, axis=1)
    if np.any(mismatch):
        raise InputError(
            f"phase: episode(s) {_few(np.flatnonzero(mismatch))} disagree with encounter_step "
            "(phase must be 0 before the first contact and 1 from it on)"
        )
    loc = r.encounter_location
    has = enc >= 0
    if np.any(np.isnan(loc) == has):
        bad = np.flatnonzero(np.isnan(loc) == has)
        raise InputError(
            f"encounter_location: episode(s) {_few(bad)} must be NaN exactly where encounter_step "
            "is -1"
        )
    if np.any((loc[has] < 0) | (loc[has] > 1)):
        raise InputError("encounter_location: arc-length fractions outside [0, 1]")
    if np.any(r.wrapped & ~has):
        bad = np.flatnonzero(r.wrapped & ~has)
        raise InputError(f"wrapped: episode(s) {_few(bad)} wrapped without an encounter")
    if np.any(r.success & ~r.wrapped):
        bad = np.flatnonzero(r.success & ~r.wrapped)
        raise InputError(f"success: episode(s) {_few(bad)} succeeded without a wrap")


def _fmt(template: tuple) -> str:
    return "(" + ", ".join(str(t) for t in template) + ")"


def _few(idx: np.ndarray, n: int = 5) -> str:
    shown = ", ".join(str(int(i)) for i in idx[:n])
    return shown + (f", ... ({len(idx)} in all)" if len(idx) > n else "")
