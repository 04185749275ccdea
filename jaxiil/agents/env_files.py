"""The env config files a run names, recorded with the run so that a later change is caught.

A config may name an env's YAML by path (`env: {name: blind_grasp, config: arm.yaml}`), and the
run's config.json keeps only that path. Evaluating or resuming the run after the file changed
would silently use another task. So the first invocation on a run directory records each named
file's SHA-256 in `env_files.json` and a copy under `env_files/`; later readers of the run
(`jaxiil train --resume`, `eval`/`analyze --run`, `gap adapt --run`) check the file against it.
A file whose bytes changed but whose YAML reads the same as the run's copy (a comment or the
layout edited, as the experiment configs' headers are when results come in) is the same task
and passes.
"""

from __future__ import annotations

import hashlib
import json
import shutil
from pathlib import Path
from typing import Any

from jaxiil.agents import checkpoint
from jaxiil.errors import InputError

RECORD = "env_files.json"
COPIES = "env_files"


def referenced_files(options: Any) -> list[str]:
    """Every `config: PATH` naming an existing file in the env options (nested envs included)."""
    found: list[str] = []
    if isinstance(options, dict):
        for key, value in options.items():
            if key == "config" and isinstance(value, str) and Path(value).is_file():
                found.append(value)
            else:
                found += referenced_files(value)
    elif isinstance(options, list | tuple):
        for value in options:
            found += referenced_files(value)
    return found


def _digest(path: str | Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def _same_yaml(a: Path, b: Path) -> bool:
    """Whether two files parse to the same YAML data (False where either does not parse)."""
    import yaml

    try:
        return yaml.safe_load(a.read_text()) == yaml.safe_load(b.read_text())
    except (OSError, UnicodeDecodeError, yaml.YAMLError):
        return False


def record(env_options: dict, run_dir: Path) -> None:
    """Record the named files of a new run (nothing if the run already has a record)."""
    run_dir = Path(run_dir)
    if (run_dir / RECORD).exists():
        return
    entries = {}
    for i, name in enumerate(dict.fromkeys(referenced_files(env_options))):
        copy = Path(COPIES) / f"{i}_{Path(name).name}"
        (run_dir / COPIES).mkdir(parents=True, exist_ok=True)
        shutil.copyfile(name, run_dir / copy)
        entries[name] = {"sha256": _digest(name), "copy": str(copy)}
    checkpoint.write_json_atomic(run_dir / RECORD, entries)


def _entries(run_dir: Path) -> dict:
    """The run's record (empty for a run from before the record, or one that names no file)."""
    path = Path(run_dir) / RECORD
    if not path.is_file():
        return {}
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as err:
        raise InputError(f"{path}: not valid JSON ({err.msg})") from None


def recorded_copy(run_dir: Path, name: str) -> str:
    """The run's own copy of the env file `name`, or `name` itself where none was recorded."""
    entry = _entries(run_dir).get(name)
    return str(Path(run_dir) / entry["copy"]) if entry else name


def check(run_dir: Path) -> None:
    """Raise InputError if a file the run recorded is gone or differs from what it trained on."""
    for name, entry in _entries(run_dir).items():
        copy = Path(run_dir) / entry["copy"]
        if not Path(name).is_file():
            raise InputError(
                f"{run_dir}: the env config file {name} it was trained with is missing here "
                f"(run from the directory it was trained in; the run's copy: {copy})"
            )
        if _digest(name) != entry["sha256"] and not _same_yaml(Path(name), copy):
            raise InputError(
                f"{run_dir}: the env config file {name} changed since the run was trained "
                f"(the run's copy: {copy}); restore it or evaluate from a directory holding it"
            )
