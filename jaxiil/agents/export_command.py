"""`jaxiil export`: write a run's newest actor as policy.npz for the numpy deploy path.

    jaxiil export --run DIR --out policy.npz [--stage exploration|iil]
"""

from __future__ import annotations

import argparse


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--run", required=True, metavar="DIR",
                        help="a `jaxiil train` run directory")
    parser.add_argument("--out", required=True, metavar="policy.npz", help="the file to write")
    parser.add_argument("--stage", choices=("exploration", "iil"), default=None,
                        help="which stage's actor (default: iil if trained, else exploration)")


def run(args: argparse.Namespace) -> int:
    from jaxiil.agents.export import export_policy

    path = export_policy(args.run, args.out, args.stage)
    print(f"wrote {path}")
    return 0
