"""`jaxiil train`: train the exploration policy and then the IIP (or one stage) from a config.

    jaxiil train --config CFG.yaml [--out DIR] [--resume] [--stage exploration|iil|both]
                 [--reference RUN] [--seed N]

Without --stage, the config's stages (`TrainConfig.stages`): the exploration reference, then
the IIP; a config whose iil stage uses no reference (the SAC ablations) trains that stage alone.

Imports nothing heavy at module level: JAX starts inside `run`, after the config is validated.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

from jaxiil.errors import InputError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--config",
        required=True,
        metavar="CFG.yaml",
        help="training config (see experiments/configs/toy_memory.yaml)",
    )
    parser.add_argument(
        "--out",
        metavar="DIR",
        default=None,
        help="run directory (default: runs/<config name>[-seed<N>])",
    )
    parser.add_argument(
        "--resume", action="store_true", help="continue the run in --out from its newest checkpoint"
    )
    parser.add_argument(
        "--stage",
        choices=("exploration", "iil", "both"),
        default=None,
        help="exploration: train the reference policy; iil: train the IIP "
        "(against a completed exploration stage in --out where the "
        "config uses it); both. Default: the stages the config needs "
        "(both; iil alone for the SAC ablations, whose iil stage uses "
        "no exploration reference)",
    )
    parser.add_argument(
        "--reference",
        metavar="RUN",
        default=None,
        help="train the iil stage (alone) against the completed exploration stage of run RUN, "
        "trained with another config; it is copied into --out",
    )
    parser.add_argument("--seed", type=int, default=None, help="override the config's seed")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    from jaxiil.agents.config import load_config, replace

    cfg = load_config(args.config)
    if args.seed is not None:
        cfg = replace(cfg, seed=args.seed)
    out = (
        Path(args.out)
        if args.out
        else Path("runs")
        / (Path(args.config).stem + (f"-seed{args.seed}" if args.seed is not None else ""))
    )
    if args.resume and not out.exists():
        raise InputError(f"--resume: run directory {out} does not exist")
    # a reference from another run leaves the iil stage to train
    default = ("iil",) if args.reference is not None else cfg.stages
    stages = {None: default, "both": ("exploration", "iil")}.get(args.stage, (args.stage,))
    if args.reference is not None and not Path(args.reference).is_dir():
        raise InputError(f"--reference: run directory {args.reference} does not exist")

    from jaxiil.agents.train import train

    results = train(
        cfg,
        out,
        stages,
        resume=args.resume,
        progress=False if args.no_progress else None,
        reference=args.reference,
    )
    for stage, res in results.items():
        ev = {k: round(v, 4) for k, v in res["final_eval"].items() if not math.isnan(v)}
        print(f"{stage}: {res['iterations']} iterations, final eval {json.dumps(ev)}")
    print(f"run directory: {out}")
    return 0
