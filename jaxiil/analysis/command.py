"""Shared code of the `jaxiil eval` and `jaxiil analyze` commands (see `eval_command` and
`analyze_command`, the modules the dispatcher loads).

Both read saved episode records (`--records FILE.npz`, the `records` schema). `--run DIR`
(rolling a trained run's checkpoints out in the simulator to fill the records) is reserved for
the glue that owns the simulator and the checkpoints; until it exists it is refused with a
message saying so. Nothing heavy is imported at module level.
"""

from __future__ import annotations

import argparse
import os

from jaxiil.errors import InputError

RUN_NOT_READY = (
    "--run DIR is not available yet: rolling out a trained run into episode records is the "
    "job of the simulator glue; save records with jaxiil.analysis.records.save_records and "
    "pass them with --records FILE.npz"
)


def add_common(parser: argparse.ArgumentParser, default_out: str, records_help: str) -> None:
    """The options both commands share: where the episodes come from and where outputs go."""
    src = parser.add_mutually_exclusive_group(required=True)
    src.add_argument(
        "--records",
        metavar="FILE.npz",
        action="append",
        help=records_help + "; the schema is in docs/analysis.md",
    )
    src.add_argument("--run", metavar="DIR", help="a training run folder (needs the rollout glue)")
    parser.add_argument(
        "--out",
        metavar="DIR",
        default=default_out,
        help=f"output folder for figures, report.md and metrics.json (default: {default_out})",
    )


def split_named(spec: str) -> tuple[str | None, str]:
    """'NAME=FILE' -> (NAME, FILE); 'FILE' -> (None, FILE)."""
    if "=" in spec and not os.path.exists(spec):
        name, path = spec.split("=", 1)
        if not name:
            raise InputError(f"--records {spec!r}: empty name before '='")
        return name, path
    return None, spec


def check_pair(values: list[int] | None, flag: str) -> tuple[int, int] | None:
    if values is None:
        return None
    if len(values) != 2 or min(values) < 1:
        raise InputError(f"{flag}: expected two positive integers, got {values}")
    return int(values[0]), int(values[1])


def check_run(args: argparse.Namespace) -> None:
    if getattr(args, "run", None):
        raise InputError(RUN_NOT_READY)


def progress(message: str) -> None:
    print(f"  {message}", flush=True)
