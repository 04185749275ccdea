"""`jaxiil analyze`: the interaction analyses of one policy's episode records.

Examples:
  jaxiil analyze --records iip.npz --checkpoint ck10k.npz --checkpoint ck50k.npz --out analysis/
  jaxiil analyze --run runs/cpu_iil --grid 6 6 --seeds 4 --checkpoints all --out results/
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
)
from jaxiil.errors import InputError

HELP = (
    "interaction analyses (actions, encounters, latent probe, wrapping modes) from episode records"
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.description = (
        "Actions before and after the first encounter (KDEs, Jensen-Shannon divergence with a "
        "bootstrap interval, aligned trajectories, displacement), when and where encounters "
        "happen, a linear probe of the latent state, wrapping modes by K-means, and behaviour "
        "at successive checkpoints."
    )
    add_common(
        parser, "analysis", "saved episode records of one policy (repeatable: the files are joined)"
    )
    parser.add_argument(
        "--checkpoint",
        metavar="FILE.npz",
        action="append",
        help="records of one training checkpoint (meta.checkpoint_step set); repeatable",
    )
    parser.add_argument(
        "--k-range",
        type=int,
        nargs=2,
        default=[2, 8],
        metavar=("KMIN", "KMAX"),
        help="numbers of wrapping modes tried; the silhouette picks one (default: 2 8)",
    )
    parser.add_argument(
        "--mode-window",
        type=float,
        default=None,
        metavar="SECONDS",
        help="post-encounter span described for the modes (default: 30, or with --run half "
        "the run's task time when that is shorter)",
    )
    parser.add_argument(
        "--bootstrap",
        type=int,
        default=1000,
        metavar="N",
        help="bootstrap resamples of the JS interval (default: 1000)",
    )
    parser.add_argument(
        "--seed", type=int, default=0, help="seed of every random choice (default: 0)"
    )
    parser.add_argument(
        "--grid",
        type=int,
        nargs=2,
        metavar=("NX", "NY"),
        help="object placement cells (with --run: where episodes are placed, default 6 6; "
        "else: the cells under the mode map, default meta.grid)",
    )
    add_run_options(parser)


def run(args: argparse.Namespace) -> int:
    # bad numbers are reported before any file is read
    k_range = check_pair(args.k_range, "--k-range")
    if k_range[0] < 2 or k_range[1] < k_range[0]:
        raise InputError(f"--k-range: expected 2 <= KMIN <= KMAX, got {list(k_range)}")
    if args.bootstrap < 0:
        raise InputError(f"--bootstrap: expected a non-negative count, got {args.bootstrap}")
    if args.mode_window is not None and args.mode_window <= 0:
        raise InputError(
            f"--mode-window: expected a positive number of seconds, got {args.mode_window}"
        )
    grid = check_pair(args.grid, "--grid")
    out = out_dir(args, "analysis")
    from jaxiil.analysis.pipeline import AnalysisSettings, analyze_records

    if args.run:
        records, checkpoints, task_time = _from_run(args, grid, out)
    else:
        records, checkpoints = _from_records(args)
        task_time = None
    mode_window = args.mode_window
    if mode_window is None:
        mode_window = 30.0 if task_time is None else min(30.0, 0.5 * task_time)
    settings = AnalysisSettings(
        k_range=k_range,
        mode_window_s=mode_window,
        n_resamples=args.bootstrap,
        seed=args.seed,
    )
    progress(f"analysing {records.n_episodes} episodes into {out}")
    analyze_records(
        records,
        out,
        settings=settings,
        checkpoints=checkpoints or None,
        placement_grid=grid,
        log=progress,
    )
    print(f"wrote {out}/report.md, metrics.json and figures")
    return 0


def _from_records(args: argparse.Namespace):
    from jaxiil.analysis.records import concatenate, load_records

    parts = []
    for path in args.records:
        progress(f"reading {path}")
        parts.append(load_records(path))
    records = parts[0] if len(parts) == 1 else concatenate(parts)
    checkpoints = {}
    for path in args.checkpoint or []:
        r = load_records(path)
        step = r.meta["checkpoint_step"]
        if step is None:
            raise InputError(
                f"{path}: meta.checkpoint_step is null; a checkpoint's records need it"
            )
        if step in checkpoints:
            raise InputError(f"{path}: a second record set for checkpoint step {step}")
        checkpoints[step] = r
    return records, checkpoints


def _from_run(args: argparse.Namespace, grid, out: str):
    """The run's newest actor on the placement grid, and each selected checkpoint."""
    if args.checkpoint:
        raise InputError("--checkpoint FILE goes with --records; with --run use --checkpoints")
    check_run_dir(args.run)
    spec = run_spec(args, grid)
    from jaxiil.analysis.from_run import RunRecords
    from jaxiil.analysis.rollout import load_stage, select_steps

    stage = load_stage(args.run, args.stage, average=args.average_last, moving=args.moving_average)
    steps = select_steps(stage.steps, args.checkpoints)
    rr = RunRecords(out, fresh=args.fresh, log=progress)
    records = rr.episodes(stage, spec)
    checkpoints = {
        step: rr.episodes(stage.single(), spec, step=step, seeds=args.checkpoint_seeds)
        for step in steps
    }
    return records, checkpoints, stage.env().config.task.task_time
