"""`jaxiil analyze`: the interaction analyses of one policy's episode records.

Example:
  jaxiil analyze --records iip.npz --checkpoint ck10k.npz --checkpoint ck50k.npz --out analysis/
"""

from __future__ import annotations

import argparse

from jaxiil.analysis.command import add_common, check_pair, check_run, progress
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
        default=30.0,
        metavar="SECONDS",
        help="post-encounter span described for the modes (default: 30)",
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


def run(args: argparse.Namespace) -> int:
    check_run(args)
    # bad numbers are reported before any file is read
    k_range = check_pair(args.k_range, "--k-range")
    if k_range[0] < 2 or k_range[1] < k_range[0]:
        raise InputError(f"--k-range: expected 2 <= KMIN <= KMAX, got {list(k_range)}")
    if args.bootstrap < 0:
        raise InputError(f"--bootstrap: expected a non-negative count, got {args.bootstrap}")
    if args.mode_window <= 0:
        raise InputError(
            f"--mode-window: expected a positive number of seconds, got {args.mode_window}"
        )
    from jaxiil.analysis.pipeline import AnalysisSettings, analyze_records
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
    settings = AnalysisSettings(
        k_range=k_range,
        mode_window_s=args.mode_window,
        n_resamples=args.bootstrap,
        seed=args.seed,
    )
    progress(f"analysing {records.n_episodes} episodes into {args.out}")
    analyze_records(
        records, args.out, settings=settings, checkpoints=checkpoints or None, log=progress
    )
    print(f"wrote {args.out}/report.md, metrics.json and figures")
    return 0
