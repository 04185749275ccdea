"""`jaxiil export`: write a run's newest actor as policy.npz for the numpy deploy path.

jaxiil export --run DIR --out policy.npz [--stage finetune|iil|exploration]
              [--mapper mapper.npz | --no-mapper] [--average-last K] [--moving-average]
"""

from __future__ import annotations

import argparse


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--run", required=True, metavar="DIR", help="a `jaxiil train` run directory"
    )
    parser.add_argument("--out", required=True, metavar="policy.npz", help="the file to write")
    parser.add_argument(
        "--stage",
        choices=("finetune", "iil", "exploration"),
        default=None,
        help="which stage's actor (default: finetune if fine-tuned, else iil if "
        "trained, else exploration)",
    )
    parser.add_argument(
        "--average-last",
        type=int,
        default=1,
        metavar="K",
        help="write the mean of the newest K checkpoints' actor weights (default: 1, the "
        "newest alone); steadier than one checkpoint (docs/results.md, session 21)",
    )
    parser.add_argument(
        "--moving-average",
        action="store_true",
        help="write the actor's moving average, which a run trained with "
        "sac.actor_average_decay saves in each checkpoint, in place of its actor",
    )
    group = parser.add_mutually_exclusive_group()
    group.add_argument(
        "--mapper",
        metavar="mapper.npz",
        default=None,
        help="observation mapper to include (default: the run's mapper.npz, if it has one)",
    )
    group.add_argument(
        "--no-mapper", action="store_true", help="leave the run's observation mapper out"
    )


def run(args: argparse.Namespace) -> int:
    from jaxiil.agents.export import export_policy

    path = export_policy(
        args.run,
        args.out,
        args.stage,
        mapper=args.mapper,
        include_mapper=not args.no_mapper,
        average_last=args.average_last,
        moving=args.moving_average,
    )
    print(f"wrote {path}")
    return 0
