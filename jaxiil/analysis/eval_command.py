"""`jaxiil eval`: success, encounter and wrap maps over the workspace, trial marks, coverage.

Examples:
  jaxiil eval --records IIP/cylinder=cyl.npz --records IIP/bottle=bottle.npz \\
      --marks trials/*.npz --marks-for IIP/cylinder --out eval/
  jaxiil eval --records cyl.npz --exploration raster=raster.npz --exploration IIP=iip.npz
"""

from __future__ import annotations

import argparse

from jaxiil.analysis.command import add_common, check_pair, check_run, progress, split_named
from jaxiil.errors import InputError

HELP = "success, encounter and wrap maps over the workspace from episode records"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.description = (
        "Maps of success rate, P(encounter) and P(wrap | encounter) per workspace cell for each "
        "record set (a condition: policy, object, size), real-robot trial marks on the success "
        "map, and the workspace coverage rate of several policies. Give a condition a name with "
        "NAME=FILE.npz (default: 'policy / object' from the file's meta)."
    )
    add_common(
        parser, "eval", "saved episode records of one condition, as [NAME=]FILE.npz (repeatable)"
    )
    parser.add_argument(
        "--grid",
        type=int,
        nargs=2,
        metavar=("NX", "NY"),
        help="object placement cells (default: meta.grid of each record set)",
    )
    parser.add_argument(
        "--marks",
        metavar="FILE.npz",
        nargs="+",
        help="trial logs (meta with object_xy and success) or a table .npz with "
        "arrays object_xy and success, drawn on one condition's success map",
    )
    parser.add_argument(
        "--marks-for", metavar="NAME", help="the condition the marks belong to (default: the first)"
    )
    parser.add_argument(
        "--exploration",
        metavar="NAME=FILE.npz",
        action="append",
        help="episodes of one policy for the coverage comparison (repeatable)",
    )
    parser.add_argument(
        "--exploration-checkpoint",
        metavar="NAME=FILE.npz",
        action="append",
        help="episodes of one policy at one training checkpoint (meta.checkpoint_step set), "
        "for the coverage rate over training (repeatable)",
    )
    parser.add_argument(
        "--coverage-grid",
        type=int,
        nargs=2,
        default=[10, 10],
        metavar=("NX", "NY"),
        help="workspace cells of the coverage rate (default: 10 10)",
    )


def run(args: argparse.Namespace) -> int:
    check_run(args)
    # bad numbers are reported before any file is read
    grid = check_pair(args.grid, "--grid")
    coverage_grid = check_pair(args.coverage_grid, "--coverage-grid")
    from jaxiil.analysis.maps import load_trial_marks
    from jaxiil.analysis.pipeline import evaluate_records
    from jaxiil.analysis.records import load_records

    conditions = {}
    for spec in args.records:
        name, path = split_named(spec)
        progress(f"reading {path}")
        records = load_records(path)
        name = name or f"{records.meta['policy']} / {records.meta['object']}"
        if name in conditions:
            raise InputError(f"--records: two record sets are named {name!r}; name them NAME=FILE")
        conditions[name] = records
    marks = {}
    if args.marks:
        target = args.marks_for or next(iter(conditions))
        if target not in conditions:
            raise InputError(f"--marks-for {target!r}: no such condition ({', '.join(conditions)})")
        marks[target] = load_trial_marks(args.marks)
    exploration = {}
    for spec in args.exploration or []:
        name, path = split_named(spec)
        records = load_records(path)
        exploration[name or records.meta["policy"]] = records
    over: dict[str, dict[int, object]] = {}
    for spec in args.exploration_checkpoint or []:
        name, path = split_named(spec)
        records = load_records(path)
        name = name or records.meta["policy"]
        step = records.meta["checkpoint_step"]
        if step is None:
            raise InputError(
                f"{path}: meta.checkpoint_step is null; a checkpoint's records need it"
            )
        if step in over.setdefault(name, {}):
            raise InputError(f"{path}: a second record set for {name!r} at step {step}")
        over[name][step] = records
    progress(f"evaluating {len(conditions)} condition(s) into {args.out}")
    evaluate_records(
        conditions,
        args.out,
        grid=grid,
        trial_marks=marks,
        exploration=exploration or None,
        exploration_checkpoints=over or None,
        coverage_grid=coverage_grid,
        log=progress,
    )
    print(f"wrote {args.out}/report.md, metrics.json and figures")
    return 0
