"""Shared code of the `jaxiil eval` and `jaxiil analyze` commands (see `eval_command` and
`analyze_command`, the modules the dispatcher loads).

Both read saved episode records (`--records FILE.npz`, the `records` schema) or roll a trained
run's checkpoints out in the simulator to make them (`--run DIR`, `rollout` and `from_run`).
Nothing heavy is imported at module level: JAX starts only for `--run`, after the options are
checked.
"""

from __future__ import annotations

import argparse
import os

from jaxiil.errors import InputError


def add_common(parser: argparse.ArgumentParser, default_out: str, records_help: str) -> None:
    """The options both commands share: where the episodes come from and where outputs go."""
    src = parser.add_mutually_exclusive_group(required=True)
    src.add_argument(
        "--records",
        metavar="FILE.npz",
        action="append",
        help=records_help + "; the schema is in docs/analysis.md",
    )
    src.add_argument(
        "--run",
        metavar="DIR",
        help="a `jaxiil train` run folder: its policy is rolled out in the simulator (the "
        "records are saved under OUT/records and reused by a later command)",
    )
    parser.add_argument(
        "--out",
        metavar="DIR",
        default=None,
        help=f"output folder for figures, report.md and metrics.json (default: {default_out}, "
        "or DIR/results with --run)",
    )


def add_run_options(parser: argparse.ArgumentParser) -> None:
    """Options of `--run DIR`: which checkpoints, and how the episodes are placed."""
    g = parser.add_argument_group("with --run DIR")
    g.add_argument(
        "--seeds", type=int, default=4, metavar="N", help="episodes per placement cell (default: 4)"
    )
    g.add_argument(
        "--stage",
        choices=("iil", "exploration"),
        default="iil",
        help="the stage whose actor is rolled out (default: iil, the IIP)",
    )
    g.add_argument(
        "--checkpoints",
        default="all",
        metavar="WHICH",
        help="checkpoints for the behaviour over training: all, last, or steps "
        "like 25,50 (default: all that the run kept)",
    )
    g.add_argument(
        "--average-last",
        type=int,
        default=1,
        metavar="K",
        help="evaluate the mean of the newest K checkpoints' actor weights in place of the "
        "newest alone (each run; the checkpoints over training stay single; default: 1)",
    )
    g.add_argument(
        "--moving-average",
        action="store_true",
        help="evaluate the actor's moving average that a run trained with "
        "sac.actor_average_decay saves in each checkpoint, in place of its actor (each run; "
        "the checkpoints over training stay the actor's)",
    )
    g.add_argument(
        "--checkpoint-seeds",
        type=int,
        default=1,
        metavar="N",
        help="episodes per cell at each checkpoint (default: 1)",
    )
    g.add_argument(
        "--chunk",
        type=int,
        default=64,
        metavar="N",
        help="episodes simulated per compiled call; bounds memory (default: 64)",
    )
    g.add_argument(
        "--wrap-turns",
        type=float,
        default=0.5,
        metavar="TURNS",
        help="turns around the object after the encounter that count as a wrap (default: 0.5)",
    )
    g.add_argument(
        "--rollout-seed",
        type=int,
        default=0,
        metavar="S",
        help="seed of the placements (the same for every policy; default: 0)",
    )
    g.add_argument(
        "--fresh",
        action="store_true",
        help="roll out again even where OUT/records holds a matching set",
    )


def run_spec(args: argparse.Namespace, grid: tuple[int, int] | None):
    """The checked `RolloutSpec` of the --run options (InputError on a bad number)."""
    from jaxiil.analysis.from_run import RolloutSpec

    for flag, value in (
        ("--seeds", args.seeds),
        ("--checkpoint-seeds", args.checkpoint_seeds),
        ("--chunk", args.chunk),
        ("--average-last", args.average_last),
    ):
        if value < 1:
            raise InputError(f"{flag}: expected a positive integer, got {value}")
    if not args.wrap_turns > 0:
        raise InputError(f"--wrap-turns: expected a positive number, got {args.wrap_turns}")
    return RolloutSpec(
        grid=grid or (6, 6),
        seeds=args.seeds,
        seed=args.rollout_seed,
        chunk=args.chunk,
        wrap_turns=args.wrap_turns,
    )


def out_dir(args: argparse.Namespace, default_out: str) -> str:
    """--out, else DIR/results with --run, else the command's default."""
    if args.out:
        return args.out
    return os.path.join(args.run, "results") if getattr(args, "run", None) else default_out


def check_run_dir(path: str) -> None:
    if not os.path.isdir(path):
        raise InputError(f"--run {path}: no such folder")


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


def progress(message: str) -> None:
    print(f"  {message}", flush=True)
