"""The exported policy file (`policy.npz`, docs/policy_format.md): write, read and check.

numpy only. `jaxiil export` (JAX side) calls `write_policy_npz`; the robot calls
`read_policy_npz`. Both check the same thing: the header's fields, and that every array the
header implies is present with its shape (`expected_shapes`).
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from ..atomic import atomic_open
from ..errors import InputError

FORMAT = "jaxiil-policy"
VERSION = 1  # an actor with one MLP head
GATED_VERSION = 2  # version 1 plus a grasp head mixed in by the actor's phase reading
VERSIONS = (VERSION, GATED_VERSION)
ACTIVATIONS = ("relu", "tanh", "elu", "silu", "gelu")


def _positive_int_list(path, key: str, value: Any, allow_empty: bool) -> list[int]:
    if not isinstance(value, list) or not all(
        isinstance(v, int) and not isinstance(v, bool) and v > 0 for v in value
    ):
        raise InputError(
            f"policy {path}: header '{key}' must be a list of positive ints, got {value!r}"
        )
    if not value and not allow_empty:
        raise InputError(f"policy {path}: header '{key}' must not be empty")
    return value


def check_header(header: Any, path: str | os.PathLike | None = "<header>") -> dict:
    """Checks a policy header (docs/policy_format.md) and returns it.

    Args:
      header: the decoded JSON header.
      path: the file, for error messages.

    Returns:
      The same dict.

    Raises:
      InputError: another format or version, or a missing or malformed field.
    """
    if not isinstance(header, dict):
        raise InputError(f"policy {path}: header must be a JSON object")
    if header.get("format") != FORMAT:
        raise InputError(f"policy {path}: format is {header.get('format')!r}, expected {FORMAT!r}")
    version = header.get("version")
    if version not in VERSIONS:
        raise InputError(
            f"policy {path}: format version {version!r} is not supported "
            f"(this reader reads versions {', '.join(map(str, VERSIONS))})"
        )
    gated = header.get("phase_gate", False)
    if not isinstance(gated, bool):
        raise InputError(f"policy {path}: header 'phase_gate' must be true or false")
    if gated != (version == GATED_VERSION):
        raise InputError(
            f"policy {path}: header 'phase_gate' is {str(gated).lower()} in a version {version} "
            f"file (version {GATED_VERSION} is exactly the gated actor's)"
        )
    for key in ("obs_dim", "act_dim"):
        v = header.get(key)
        if not isinstance(v, int) or isinstance(v, bool) or v <= 0:
            raise InputError(f"policy {path}: header '{key}' must be a positive int, got {v!r}")
    _positive_int_list(path, "gru_sizes", header.get("gru_sizes"), allow_empty=False)
    _positive_int_list(path, "mlp_hidden", header.get("mlp_hidden", []), allow_empty=True)
    if header.get("activation", "relu") not in ACTIVATIONS:
        raise InputError(
            f"policy {path}: activation {header.get('activation')!r} is not one of {ACTIVATIONS}"
        )
    if not isinstance(header.get("prev_action", False), bool):
        raise InputError(f"policy {path}: header 'prev_action' must be true or false")
    hz = header.get("control_hz", 1.0)
    if not isinstance(hz, int | float) or isinstance(hz, bool) or not hz > 0:
        raise InputError(f"policy {path}: header 'control_hz' must be a number > 0, got {hz!r}")
    mapper = header.get("mapper")
    if mapper is not None:
        if not isinstance(mapper, dict):
            raise InputError(f"policy {path}: header 'mapper' must be null or an object")
        _positive_int_list(path, "mapper.gru_sizes", mapper.get("gru_sizes"), False)
        if not isinstance(mapper.get("residual", True), bool):
            raise InputError(f"policy {path}: header 'mapper.residual' must be true or false")
    return header


def _gru_shapes(prefix: str, d_in: int, sizes: list[int]) -> dict[str, tuple[int, ...]]:
    shapes = {}
    for layer, h in enumerate(sizes):
        shapes[f"{prefix}/gru{layer}/w_x"] = (d_in, 3 * h)
        shapes[f"{prefix}/gru{layer}/b_x"] = (3 * h,)
        shapes[f"{prefix}/gru{layer}/w_h"] = (h, 3 * h)
        shapes[f"{prefix}/gru{layer}/b_hn"] = (h,)
        d_in = h
    return shapes


def expected_shapes(header: dict) -> dict[str, tuple[int, ...]]:
    """Every array a (checked) header implies, with its shape.

    Args:
      header: a header that passed `check_header`.

    Returns:
      key -> shape, e.g. `actor/gru0/w_x` -> (D_0, 3 H).
    """
    obs_dim, act_dim = header["obs_dim"], header["act_dim"]
    d_in = obs_dim + (act_dim if header.get("prev_action", False) else 0)
    shapes: dict[str, tuple[int, ...]] = {"obs_offset": (obs_dim,), "obs_scale": (obs_dim,)}
    shapes.update(_gru_shapes("actor", d_in, header["gru_sizes"]))
    state = header["gru_sizes"][-1]
    heads = ["actor"]
    if header.get("phase_gate", False):
        heads.append("actor/grasp")
        shapes["actor/phase_gate/w"], shapes["actor/phase_gate/b"] = (state,), ()
    for prefix in heads:
        width = state
        for j, out in enumerate(header.get("mlp_hidden", [])):
            shapes[f"{prefix}/mlp{j}/w"], shapes[f"{prefix}/mlp{j}/b"] = (width, out), (out,)
            width = out
        for head in ("mean", "log_std"):
            shapes[f"{prefix}/{head}/w"] = (width, act_dim)
            shapes[f"{prefix}/{head}/b"] = (act_dim,)
    mapper = header.get("mapper")
    if mapper is not None:
        shapes.update(_gru_shapes("mapper", obs_dim, mapper["gru_sizes"]))
        h = mapper["gru_sizes"][-1]
        shapes["mapper/out/w"], shapes["mapper/out/b"] = (h, obs_dim), (obs_dim,)
    return shapes


def check_arrays(
    header: dict, arrays: dict[str, Any], path: str | os.PathLike | None = "<arrays>"
) -> dict[str, np.ndarray]:
    """Checks that every implied array is present, floating, finite and of its shape.

    Args:
      header: a checked header.
      arrays: key -> array; keys the header does not imply are ignored.
      path: the file, for error messages.

    Returns:
      The implied arrays as float32.

    Raises:
      InputError: naming the first missing or malformed array.
    """
    out = {}
    for key, shape in expected_shapes(header).items():
        if key not in arrays:
            raise InputError(f"policy {path}: array '{key}' is missing (the header implies it)")
        arr = np.asarray(arrays[key])
        if not np.issubdtype(arr.dtype, np.floating):
            raise InputError(f"policy {path}: array '{key}' has dtype {arr.dtype}, not float32")
        if arr.shape != shape:
            raise InputError(
                f"policy {path}: array '{key}' has shape {arr.shape}, expected {shape}"
            )
        if not np.all(np.isfinite(arr)):
            raise InputError(f"policy {path}: array '{key}' holds non-finite values")
        out[key] = arr.astype(np.float32)
    return out


def write_policy_npz(path: str | os.PathLike, header: dict, arrays: dict[str, Any]) -> Path:
    """Checks and writes a policy file atomically (temp file, then `os.replace`).

    Args:
      path: the `.npz` to write.
      header: the header of docs/policy_format.md; `format` and `version` are filled in when
        absent (version 2 for a gated actor, `phase_gate: true`, else 1).
      arrays: every array the header implies (float, cast to float32); extra keys are refused so
        that a typo in a key name is not silently dropped.

    Returns:
      The path written.

    Raises:
      InputError: a bad header, a missing, extra or malformed array (nothing is written).
    """
    path = Path(path)
    version = GATED_VERSION if header.get("phase_gate") is True else VERSION
    header = {"format": FORMAT, "version": version, **header}
    check_header(header, path)
    extra = sorted(set(arrays) - set(expected_shapes(header)) - {"header"})
    if extra:
        raise InputError(f"policy {path}: arrays not implied by the header: {', '.join(extra)}")
    checked = check_arrays(header, arrays, path)
    try:
        header_json = json.dumps(header, allow_nan=False)
    except (TypeError, ValueError) as err:
        raise InputError(f"policy {path}: header is not JSON-able ({err})") from None
    with atomic_open(path, "wb") as f:
        np.savez(f, header=np.array(header_json), **checked)
    return path


def read_policy_npz(path: str | os.PathLike) -> tuple[dict, dict[str, np.ndarray]]:
    """Reads and checks a policy file.

    Args:
      path: a `policy.npz`.

    Returns:
      (header dict, key -> float32 array of every implied array).

    Raises:
      InputError: the file is missing or unreadable, of another format or version, or lacks an
        array.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"policy {path}: no such file")
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
    except (OSError, ValueError, EOFError) as err:
        raise InputError(f"policy {path}: not a readable .npz ({err})") from None
    if "header" not in arrays or arrays["header"].shape != () or arrays["header"].dtype.kind != "U":
        raise InputError(f"policy {path}: no 0-d string array 'header' (is it a jaxiil policy?)")
    try:
        header = json.loads(str(arrays["header"][()]))
    except json.JSONDecodeError as err:
        raise InputError(f"policy {path}: header is not valid JSON ({err.msg})") from None
    check_header(header, path)
    return header, check_arrays(header, arrays, path)
