"""`jaxiil eval`: success, encounter and wrap maps over the workspace, trial marks, coverage.

Examples:
  jaxiil eval --records IIP/cylinder=cyl.npz --records IIP/bottle=bottle.npz \\
      --marks trials/*.npz --marks-for IIP/cylinder --out eval/
  jaxiil eval --records cyl.npz --exploration raster=raster.npz --exploration IIP=iip.npz
  jaxiil eval --run runs/cpu_iil --compare RNN=runs/cpu_rsac --compare MLP=runs/cpu_mlp_sac \\
      --grid 6 6 --seeds 4 --out results/
"""

from __future__ import annotations

import argparse

from jaxiil.analysis.command import (
    add_common,
    add_run_options,
    check_pair,
    check_run_dir,
    out_dir,
    progress,
    run_spec,
    split_named,
)
from jaxiil.errors import InputError

OTHER_OBJECTS = ("box", "bottle", "spheres", "capsule")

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
    add_run_options(parser)
    g = parser.add_argument_group("eval --run DIR")
    g.add_argument(
        "--objects",
        nargs="*",
        default=list(OTHER_OBJECTS),
        metavar="SHAPE",
        help="other objects, each its own condition (default: "
        f"{' '.join(OTHER_OBJECTS)}; none: give the flag alone)",
    )
    g.add_argument(
        "--other-seeds",
        type=int,
        default=2,
        metavar="N",
        help="episodes per cell for the other objects, sizes and masses (default: 2)",
    )
    g.add_argument(
        "--sizes",
        type=float,
        nargs="*",
        default=[0.025, 0.045],
        metavar="M",
        help="object radii (m) of the training shape, one condition each (default: 0.025 0.045)",
    )
    g.add_argument(
        "--masses",
        type=float,
        nargs="*",
        default=[0.05, 0.2],
        metavar="KG",
        help="object masses (kg) of the training object, one condition each (default: 0.05 0.2)",
    )
    g.add_argument(
        "--compare",
        metavar="NAME=DIR",
        action="append",
        help="another run (an ablation) rolled out on the same placements for the "
        "coverage comparison and its evolution over training (repeatable)",
    )
    g.add_argument(
        "--compare-checkpoints",
        default=None,
        metavar="WHICH",
        help="checkpoints of the --compare runs over training: all, last or steps "
        "(default: as --checkpoints)",
    )
    g.add_argument(
        "--no-raster",
        action="store_true",
        help="leave the raster-scan baseline out of the coverage comparison",
    )


def run(args: argparse.Namespace) -> int:
    # bad numbers are reported before any file is read
    grid = check_pair(args.grid, "--grid")
    coverage_grid = check_pair(args.coverage_grid, "--coverage-grid")
    out = out_dir(args, "eval")
    from jaxiil.analysis.maps import load_trial_marks
    from jaxiil.analysis.pipeline import evaluate_records

    if args.run:
        conditions, exploration, over = _from_run(args, grid, out)
    else:
        conditions, exploration, over = _from_records(args)
    marks = {}
    if args.marks:
        target = args.marks_for or next(iter(conditions))
        if target not in conditions:
            raise InputError(f"--marks-for {target!r}: no such condition ({', '.join(conditions)})")
        marks[target] = load_trial_marks(args.marks)
    progress(f"evaluating {len(conditions)} condition(s) into {out}")
    evaluate_records(
        conditions,
        out,
        grid=grid,
        trial_marks=marks,
        exploration=exploration or None,
        exploration_checkpoints=over or None,
        coverage_grid=coverage_grid,
        log=progress,
    )
    print(f"wrote {out}/report.md, metrics.json and figures")
    return 0


def _from_records(args: argparse.Namespace):
    """The conditions, exploration sets and checkpoint sets named by --records and friends."""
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
    return conditions, exploration, over


def _check_run_args(args: argparse.Namespace) -> list[tuple[str, str]]:
    """The --run options checked before JAX starts; returns the (name, dir) of --compare."""
    from jaxiil.arm.config import SHAPES

    if args.exploration or args.exploration_checkpoint:
        raise InputError("--exploration and --exploration-checkpoint go with --records, not --run")
    for shape in args.objects:
        if shape not in SHAPES:
            raise InputError(f"--objects: unknown shape {shape!r}; shapes: {', '.join(SHAPES)}")
    if args.other_seeds < 1:
        raise InputError(f"--other-seeds: expected a positive integer, got {args.other_seeds}")
    for flag, values in (("--sizes", args.sizes), ("--masses", args.masses)):
        if any(not v > 0 for v in values):
            raise InputError(f"{flag}: every value must be > 0, got {values}")
    check_run_dir(args.run)
    compare = []
    for spec in args.compare or []:
        if "=" not in spec or not spec.split("=", 1)[0]:
            raise InputError(f"--compare {spec!r}: expected NAME=DIR")
        name, path = spec.split("=", 1)
        check_run_dir(path)
        compare.append((name, path))
    return compare


def _from_run(args: argparse.Namespace, grid, out: str):
    """Roll the run (and the --compare runs, and the raster scan) out into record sets."""
    compare = _check_run_args(args)
    spec = run_spec(args, grid)
    from jaxiil.analysis.from_run import RunRecords
    from jaxiil.analysis.rollout import load_stage, select_steps

    main = load_stage(args.run, args.stage, average=args.average_last, moving=args.moving_average)
    others = [
        load_stage(path, args.stage, name, args.average_last, args.moving_average)
        for name, path in compare
    ]
    names = [main.name] + [o.name for o in others]
    if len(set(names)) != len(names):
        raise InputError(
            f"--compare: two runs are named alike ({', '.join(names)}); name them NAME=DIR"
        )
    steps = {main.name: select_steps(main.steps, args.checkpoints)}
    for o in others:
        steps[o.name] = select_steps(o.steps, args.compare_checkpoints or args.checkpoints)
    rr = RunRecords(out, fresh=args.fresh, log=progress)
    shape = main.env().config.object.shape
    base = rr.episodes(main, spec)
    conditions = {f"{main.name} / {shape}": base}
    other = dict(seeds=args.other_seeds)
    for s in args.objects:
        if s != shape:
            conditions[f"{main.name} / {s}"] = rr.episodes(main, spec, shape=s, **other)
    for r in args.sizes:
        conditions[f"{main.name} / {shape} r={r:g} m"] = rr.episodes(main, spec, radius=r, **other)
    for m in args.masses:
        conditions[f"{main.name} / {shape} {m:g} kg"] = rr.episodes(main, spec, mass=m, **other)
    exploration = {main.name: base}
    for o in others:
        exploration[o.name] = rr.episodes(o, spec)
    if not args.no_raster:
        exploration["raster"] = rr.episodes(main, spec, scripted="raster")
    over = {
        s.name: {
            step: rr.episodes(s.single(), spec, step=step, seeds=args.checkpoint_seeds)
            for step in steps[s.name]
        }
        for s in [main, *others]
    }
    return conditions, exploration, over
