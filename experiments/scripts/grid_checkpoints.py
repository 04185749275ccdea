"""A run's grid success over its last few checkpoints: a steadier figure than the last one alone
(docs/results.md, session 10).

One checkpoint's grid figure is noisy: a run's training evaluations swing from 0 to 5 of 32
between neighbouring checkpoints. This rolls the grid of `jaxiil eval --run` (the same
placements, `--rollout-seed`, and the same record cache under OUT/records, so a later
`jaxiil eval --out OUT` reuses the newest checkpoint's set) out at each of the newest `--last`
checkpoints (`--every M`: of those, the steps that are multiples of M), and prints each
checkpoint's success, encounter and wrap counts and the pooled success with its 95 % Wilson
interval. The checkpoints of one run are not independent samples of a policy; the pooled
figure is a mean over the end of training, its interval the placements' noise only.

`--average K` adds one more row: the actor whose weights are the mean of the newest K
checkpoints' (`jaxiil.agents.checkpoint.average_actors`), on the same placements. With
`--each`, that mean is also rolled out at every one of the `--last` checkpoints with K kept
checkpoints ending at it (the JSON's `averaged`): the averaged actor along the run.
`--moving-average` rolls out each checkpoint's moving average of the actor (a run trained with
`sac.actor_average_decay`) in place of its actor, in every row (the JSON's `moving_average`).

`--save FILE` writes the figures as JSON to FILE, the input of grid_curve.py (success against
training iterations, over seeds).

    python experiments/scripts/grid_checkpoints.py --run RUN [--last 4] [--every M]
        [--average K [--each]] [--moving-average] [--grid 6 6] [--seeds 4] [--out RUN/results]
        [--json] [--save FILE]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from jaxiil.analysis.from_run import RolloutSpec, RunRecords
from jaxiil.analysis.maps import overall_rates, proportion
from jaxiil.analysis.rollout import load_stage
from jaxiil.errors import InputError


def counts(records) -> dict:
    """Episodes, lifts, encounters and wraps after an encounter of one record set."""
    rates = overall_rates(records)
    return {
        "episodes": rates["success"]["n"],
        "success": rates["success"]["k"],
        "encounter": rates["encounter"]["k"],
        "wrap": rates["wrap_given_encounter"]["k"],
    }


def over_checkpoints(
    run: Path,
    last: int,
    spec: RolloutSpec,
    out: Path,
    stage: str,
    average: int | None = None,
    each: bool = False,
    every: int | None = None,
    moving: bool = False,
) -> dict:
    """Grid counts of the newest `last` checkpoints (of those, with `every`, only the steps
    that are multiples of it: a long run's curve at a lower cost), pooled; with `average`,
    also the mean of the newest `average` actors, and with `each` that mean at every
    rolled-out checkpoint that has `average` kept checkpoints ending at it (`averaged`: does
    averaging help as much early and late in a run?). `moving`: each checkpoint's moving
    average of the actor in place of its actor, throughout."""
    trained = load_stage(run, stage, moving=moving)
    steps = [s for s in trained.steps[-last:] if every is None or s % every == 0]
    if not steps:
        raise InputError(
            f"--run {run}: none of the newest {last} checkpoints is a multiple of {every}"
        )
    rr = RunRecords(str(out), log=print)
    rows = {step: counts(rr.episodes(trained, spec, step=step)) for step in steps}
    k = sum(r["success"] for r in rows.values())
    n = sum(r["episodes"] for r in rows.values())
    pooled = proportion(k, n)
    extra = {}
    if average is not None:
        mean_actor = load_stage(run, stage, average=average, moving=moving)
        extra["average"] = {
            **counts(rr.episodes(mean_actor, spec)),  # InputError if fewer are kept
            "steps": list(mean_actor.steps[-average:]),
        }
        if each:
            kept = list(trained.steps)
            extra["averaged"] = {
                "k": average,
                "checkpoints": {
                    str(step): counts(rr.episodes(mean_actor, spec, step=step))
                    for step in steps
                    if kept.index(step) + 1 >= average
                },
            }
    return {
        "run": str(run),
        "stage": stage,
        **({"moving_average": True} if moving else {}),
        "checkpoints": {str(s): r for s, r in rows.items()},
        "pooled": {
            "success": k,
            "episodes": n,
            "rate": pooled["rate"],
            "ci95": [pooled["low"], pooled["high"]],
        },
        **extra,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--run", type=Path, required=True, help="a jaxiil train run folder")
    ap.add_argument("--last", type=int, default=4, help="newest checkpoints to roll out")
    ap.add_argument(
        "--every", type=int, metavar="M", help="of those, only the steps that are multiples of M"
    )
    ap.add_argument("--grid", type=int, nargs=2, default=[6, 6], metavar=("NX", "NY"))
    ap.add_argument("--seeds", type=int, default=4, help="episodes per placement cell")
    ap.add_argument("--rollout-seed", type=int, default=0, help="seed of the placements")
    ap.add_argument(
        "--average",
        type=int,
        metavar="K",
        help="also roll out the mean of the newest K checkpoints' actor weights",
    )
    ap.add_argument(
        "--each",
        action="store_true",
        help="with --average K: the mean of the K checkpoints ending at each rolled-out one",
    )
    ap.add_argument(
        "--moving-average",
        action="store_true",
        help="each checkpoint's moving average of the actor (sac.actor_average_decay) in "
        "place of its actor",
    )
    ap.add_argument("--stage", choices=("iil", "exploration"), default="iil")
    ap.add_argument("--out", type=Path, help="results folder (default: RUN/results)")
    ap.add_argument("--json", action="store_true", help="print the figures as JSON")
    ap.add_argument("--save", type=Path, help="also write the figures as JSON to this file")
    args = ap.parse_args()
    if min(args.last, args.seeds, *args.grid, args.average or 1, args.every or 1) < 1:
        raise SystemExit("--last, --every, --average, --seeds and --grid must be positive")
    if args.each and args.average is None:
        raise SystemExit("--each needs --average K")
    spec = RolloutSpec(grid=tuple(args.grid), seeds=args.seeds, seed=args.rollout_seed)
    out = args.out or args.run / "results"
    try:
        result = over_checkpoints(
            args.run,
            args.last,
            spec,
            out,
            args.stage,
            args.average,
            args.each,
            args.every,
            args.moving_average,
        )
    except InputError as err:
        raise SystemExit(f"grid_checkpoints: {err}") from None
    if args.save is not None:
        args.save.write_text(json.dumps(result, indent=2) + "\n")
    if args.json:
        print(json.dumps(result, indent=2))
        return
    what = ", the actor's moving average" if args.moving_average else ""
    print(f"\n{args.run} ({args.stage}{what}), grid {args.grid[0]}x{args.grid[1]} x {args.seeds}")
    print("| checkpoint | success | encounter | wrap / encounter |")
    print("| --- | --- | --- | --- |")
    for step, r in result["checkpoints"].items():
        print(
            f"| {step} | {r['success']}/{r['episodes']} | {r['encounter']}/{r['episodes']} "
            f"| {r['wrap']}/{r['encounter']} |"
        )
    p = result["pooled"]
    print(
        f"| pooled | {p['success']}/{p['episodes']} = {100 * p['rate']:.1f} % "
        f"(95 % CI {100 * p['ci95'][0]:.1f}-{100 * p['ci95'][1]:.1f} %) | | |"
    )
    if "average" in result:
        a = result["average"]
        print(
            f"| mean of {a['steps'][0]}-{a['steps'][-1]} ({len(a['steps'])}) "
            f"| {a['success']}/{a['episodes']} | {a['encounter']}/{a['episodes']} "
            f"| {a['wrap']}/{a['encounter']} |"
        )
    averaged = result.get("averaged", {"checkpoints": {}})
    for step, r in averaged["checkpoints"].items():
        print(
            f"| mean of {averaged['k']} ending at {step} | {r['success']}/{r['episodes']} "
            f"| {r['encounter']}/{r['episodes']} | {r['wrap']}/{r['encounter']} |"
        )


if __name__ == "__main__":
    main()
