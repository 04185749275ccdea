"""Trial logs: one `.npz` file a trial, written by the simulator, the reality model and the robot.

numpy only: `jaxiil.deploy` runs this on the computer beside the robot. The format is the one of
DESIGN.md ("Trial log"):

| key | shape | meaning |
| --- | --- | --- |
| `t` | (K,) | control-step times, seconds from the trial's start, strictly increasing |
| `actions` | (K, 4) | policy outputs in [-1, 1]: tendon 1, tendon 2, base x, base y |
| `obs` | (K, 36) | four IMU rotation matrices, base to tip, each row-major |
| `base_position` | (K, 3) | commanded base position, metres |
| `imu_t`, `imu_raw` | (M,), (M, 4, 6) | optional, together: raw accelerometer (m/s²) and gyroscope
  (rad/s) samples, times non-decreasing |
| `meta` | () str | JSON object with at least `source` (`sim`, `reality-model`, `robot`) |

Any other key is an extra (the robot adds sensor frames, motor read-backs and events): it must be
a numeric or string array, and a floating-point extra must be finite; extras are not checked
further.

Every fault raises `jaxiil.errors.InputError` naming the file, the key and what is wrong.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from jaxiil.atomic import atomic_open
from jaxiil.errors import InputError

# a row of `obs` holds 3x3 blocks that must be rotations: |R R^T - I|_max and |det R - 1| below
# this. float32 storage alone gives ~1e-7; a normalised quaternion filter stays near 1e-6, so
# 1e-3 only rejects what is not a rotation (a scaled, sheared or reflected matrix).
ROTATION_TOL = 1e-3
# actions come out of a tanh; float rounding may push them a hair past the bounds
ACTION_TOL = 1e-6
# unit sanity checks: a base beyond 10 m is in millimetres; an accelerometer over 16 g or a gyro
# over 2000 deg/s (35 rad/s) is beyond the LSM6DSOX's ranges and so in the wrong unit
MAX_BASE_M = 10.0
MAX_ACCEL_MS2 = 16 * 9.81
MAX_GYRO_RADS = 35.0

SOURCES = ("sim", "reality-model", "robot")
REQUIRED = ("t", "actions", "obs", "base_position", "meta")
N_IMU = 4


def _fail(path: str | os.PathLike | None, key: str, fault: str) -> InputError:
    where = f"{path}: " if path is not None else ""
    return InputError(f"trial log {where}key '{key}': {fault}")


def _float_array(path, key: str, value: Any, ndim_shape: tuple) -> np.ndarray:
    """Checks dtype (floating), shape (None = any length) and finiteness of one array."""
    arr = np.asarray(value)
    if not np.issubdtype(arr.dtype, np.floating):
        raise _fail(path, key, f"dtype {arr.dtype} is not a floating-point type")
    if arr.ndim != len(ndim_shape) or any(
        want is not None and got != want for got, want in zip(arr.shape, ndim_shape, strict=True)
    ):
        want = "(" + ", ".join("K" if w is None else str(w) for w in ndim_shape) + ")"
        raise _fail(path, key, f"shape {arr.shape}, expected {want}")
    if not np.all(np.isfinite(arr)):
        bad = int(np.argwhere(~np.isfinite(arr))[0][0])
        raise _fail(path, key, f"non-finite value at row {bad}")
    return arr


def rotation_fault(obs: np.ndarray, tol: float = ROTATION_TOL) -> str | None:
    """Says why the rows of `obs` are not four rotation matrices each, or None when they are.

    Args:
      obs: (K, 36) rows of four row-major 3x3 matrices.
      tol: bound on max |R R^T - I| and on |det R - 1|.

    Returns:
      None, or a sentence naming the first bad row and block.
    """
    mats = np.asarray(obs, dtype=np.float64).reshape(-1, N_IMU, 3, 3)
    ortho = np.abs(mats @ np.swapaxes(mats, -1, -2) - np.eye(3)).max(axis=(-1, -2))
    det = np.linalg.det(mats)
    bad = (ortho > tol) | (np.abs(det - 1.0) > tol)
    if not bad.any():
        return None
    k, i = (int(v) for v in np.argwhere(bad)[0])
    return (
        f"row {k}, IMU {i} is not a rotation matrix (|R R^T - I| = {ortho[k, i]:.2e}, "
        f"det = {det[k, i]:.4f}; tolerance {tol:g})"
    )


def _check_meta(path, value: Any) -> dict:
    arr = np.asarray(value)
    if arr.shape != () or arr.dtype.kind not in "US":
        got = f"{arr.dtype} {arr.shape}"
        raise _fail(path, "meta", f"must be a 0-d string array of JSON, got {got}")
    try:
        meta = json.loads(str(arr[()]))
    except json.JSONDecodeError as err:
        raise _fail(path, "meta", f"is not valid JSON ({err.msg} at char {err.pos})") from None
    if not isinstance(meta, dict):
        raise _fail(path, "meta", f"JSON must be an object, got {type(meta).__name__}")
    if meta.get("source") not in SOURCES:
        raise _fail(path, "meta", f"'source' is {meta.get('source')!r}, expected one of {SOURCES}")
    return meta


def validate_trial(arrays: dict[str, Any], path: str | os.PathLike | None = None) -> dict:
    """Checks one trial's arrays and returns them as numpy arrays, `meta` parsed to a dict.

    Args:
      arrays: the keys of the table in the module docstring (`meta` as a JSON string or 0-d
        string array), plus any extras.
      path: the file the arrays came from, for error messages.

    Returns:
      A new dict: `t` (K,), `actions` (K, 4), `obs` (K, 36), `base_position` (K, 3), optionally
      `imu_t` (M,) and `imu_raw` (M, 4, 6), `meta` (dict), and the extras unchanged.

    Raises:
      InputError: naming the file, the key and the fault.
    """
    missing = [k for k in REQUIRED if k not in arrays]
    if missing:
        raise _fail(path, missing[0], f"missing (required keys: {', '.join(REQUIRED)})")
    out: dict[str, Any] = {}
    t = _float_array(path, "t", arrays["t"], (None,))
    k = t.shape[0]
    if k < 1:
        raise _fail(path, "t", "no control steps (K = 0)")
    if np.any(np.diff(t) <= 0):
        i = int(np.argwhere(np.diff(t) <= 0)[0][0])
        raise _fail(path, "t", f"times do not increase (t[{i}] = {t[i]}, t[{i + 1}] = {t[i + 1]})")
    out["t"] = t
    actions = _float_array(path, "actions", arrays["actions"], (k, 4))
    if np.any(np.abs(actions) > 1.0 + ACTION_TOL):
        row = int(np.argwhere(np.abs(actions) > 1.0 + ACTION_TOL)[0][0])
        raise _fail(path, "actions", f"row {row} is outside [-1, 1]: {actions[row].tolist()}")
    out["actions"] = actions
    obs = _float_array(path, "obs", arrays["obs"], (k, 36))
    fault = rotation_fault(obs)
    if fault:
        raise _fail(path, "obs", fault)
    out["obs"] = obs
    base = _float_array(path, "base_position", arrays["base_position"], (k, 3))
    if np.any(np.abs(base) > MAX_BASE_M):
        raise _fail(path, "base_position", f"|value| over {MAX_BASE_M} m: is it in metres?")
    out["base_position"] = base
    has_t, has_raw = "imu_t" in arrays, "imu_raw" in arrays
    if has_t != has_raw:
        missing = "imu_raw" if has_t else "imu_t"
        raise _fail(path, missing, "missing: imu_t and imu_raw come together")
    if has_t:
        imu_t = _float_array(path, "imu_t", arrays["imu_t"], (None,))
        if np.any(np.diff(imu_t) < 0):
            raise _fail(path, "imu_t", "times decrease")
        raw = _float_array(path, "imu_raw", arrays["imu_raw"], (imu_t.shape[0], N_IMU, 6))
        if raw.size and np.abs(raw[..., :3]).max() > MAX_ACCEL_MS2:
            raise _fail(path, "imu_raw", f"accelerometer over {MAX_ACCEL_MS2:.0f}: is it in m/s²?")
        if raw.size and np.abs(raw[..., 3:]).max() > MAX_GYRO_RADS:
            raise _fail(path, "imu_raw", f"gyroscope over {MAX_GYRO_RADS} : is it in rad/s?")
        out["imu_t"], out["imu_raw"] = imu_t, raw
    out["meta"] = _check_meta(path, arrays["meta"])
    for key, value in arrays.items():
        if key in out:
            continue
        arr = np.asarray(value)
        if arr.dtype.kind not in "biufUS":
            raise _fail(path, key, f"extra key of unsupported dtype {arr.dtype}")
        if arr.dtype.kind == "f" and not np.all(np.isfinite(arr)):
            raise _fail(path, key, "non-finite value in an extra key")
        out[key] = arr
    return out


def write_trial(path: str | os.PathLike, meta: dict | None = None, **arrays: Any) -> Path:
    """Validates one trial and writes it atomically (a temp file, then `os.replace`).

    Args:
      path: the `.npz` to write; its folder must exist.
      meta: JSON-able dict, with at least `source`.
      **arrays: `t`, `actions`, `obs`, `base_position`, optional `imu_t`, `imu_raw`, extras.

    Returns:
      The path written.

    Raises:
      InputError: the arrays break the format (nothing is written).
    """
    path = Path(path)
    if "meta" in arrays:
        raise _fail(path, "meta", "pass meta as the keyword `meta=dict`")
    try:
        meta_json = json.dumps(meta if meta is not None else {}, allow_nan=False)
    except (TypeError, ValueError) as err:
        raise _fail(path, "meta", f"is not JSON-able ({err})") from None
    checked = validate_trial({**arrays, "meta": meta_json}, path)
    to_save = {k: v for k, v in checked.items() if k != "meta"}
    to_save["meta"] = np.array(meta_json)
    if not path.parent.is_dir():
        raise InputError(f"trial log {path}: folder {path.parent} does not exist")
    with atomic_open(path, "wb", fsync=True) as f:
        np.savez(f, **to_save)
    return path


def read_trial(path: str | os.PathLike) -> dict:
    """Reads and checks one trial log.

    Args:
      path: a `.npz` trial log.

    Returns:
      The dict of `validate_trial` (arrays, `meta` as a dict).

    Raises:
      InputError: the file is missing, unreadable, or breaks the format.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"trial log {path}: no such file")
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
    except (OSError, ValueError, EOFError) as err:
        raise InputError(f"trial log {path}: not a readable .npz ({err})") from None
    return validate_trial(arrays, path)


def read_trials(folder: str | os.PathLike) -> list[dict]:
    """Reads every `*.npz` trial log of a folder, in file-name order.

    Args:
      folder: a folder of trial logs.

    Returns:
      One dict a file (as `read_trial`), each with an added `path` (str).

    Raises:
      InputError: the folder is missing or holds no trial log, or any log is bad.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise InputError(f"trial logs: {folder} is not a folder")
    files = sorted(p for p in folder.glob("*.npz") if not p.name.startswith("."))
    if not files:
        raise InputError(f"trial logs: {folder} holds no *.npz file")
    trials = []
    for p in files:
        trial = read_trial(p)
        trial["path"] = str(p)
        trials.append(trial)
    return trials
