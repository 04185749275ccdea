"""`jaxiil gap`: trial logs from the reality model, the gap's diagnosis, its self-check, adaptation.

    jaxiil gap simulate --effects NAME=VALUE,... --trials N --seed S --out DIR
    jaxiil gap diagnose --logs DIR --out REPORT_DIR
    jaxiil gap selfcheck --draws N --seed S --out DIR
    jaxiil gap adapt ...   (mapper and fine-tuning: jaxiil.reality.adapt_command)

Effects and their units: docs/reality.md, or `jaxiil gap simulate --help`.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from jaxiil.errors import InputError


def _effects_help() -> str:
    from jaxiil.reality.effects import SPECS

    return "; ".join(
        f"{s.name} ({s.unit}, plausible {s.plausible[0]:g}..{s.plausible[1]:g})"
        for s in SPECS.values()
    )


def _adapt_module():
    try:
        return importlib.import_module("jaxiil.reality.adapt_command")
    except ModuleNotFoundError as err:
        if err.name == "jaxiil.reality.adapt_command":
            return None
        raise


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="gap_command", metavar="SUBCOMMAND")
    sub.required = True
    p = sub.add_parser(
        "simulate",
        help="trial logs from the reality model (nominal simulator + effects)",
        description="Write N trial logs of the reality model with random smooth actions. "
        "Effects: " + _effects_help(),
    )
    p.add_argument("--effects", default="", help="NAME=VALUE,... (empty: the nominal simulator)")
    p.add_argument(
        "--effects-file", default=None, help="YAML form of the effects (docs/reality.md)"
    )
    p.add_argument("--trials", type=int, default=8, help="number of trials (default 8)")
    p.add_argument("--seed", type=int, default=0, help="seed of the actions, placements, effects")
    p.add_argument("--seconds", type=float, default=None, help="trial length (default 6 s)")
    p.add_argument("--out", required=True, help="folder for the trial logs (must hold none)")
    p.set_defaults(_gap=_simulate)

    p = sub.add_parser(
        "diagnose",
        help="where the sim-to-real gap lies, which effect explains it, how far it shrinks",
        description="Replay trial logs in the nominal simulator, break the gap down, fit every "
        "candidate effect on half of the trials and score it on the other half; writes "
        "report.json, report.md and figures into --out.",
    )
    p.add_argument("--logs", required=True, help="folder of trial logs (*.npz)")
    p.add_argument("--out", required=True, help="folder for report.json, report.md, figures")
    p.add_argument("--effects", default=None, help="candidate effects, comma separated (all)")
    p.add_argument(
        "--grad-steps",
        type=int,
        default=0,
        help="gradient steps through the simulator on the two best simulated candidates after "
        "their sweeps (a Newton step, then sign-adaptive steps; kept only when the replayed "
        "train loss falls). Default 0: the sweeps already meet the self-check's floors, and on "
        "a 2-core CPU the reverse pass compiles for ~3 min and a step costs ~1 s per trial-"
        "second; 4 steps cut a planted stiffness's residual gap from 0.25 to 0.01 deg "
        "(docs/reality.md)",
    )
    p.add_argument(
        "--max-combined",
        type=int,
        default=None,
        help="most effects the greedy combination names (default: diagnose.MAX_COMBINED, 3; "
        "each more costs a round of two candidate fits)",
    )
    p.set_defaults(_gap=_diagnose)

    p = sub.add_parser(
        "selfcheck",
        help="score the diagnosis on reality-model logs whose effects it is not told",
        description="Draw effects and magnitudes at random (single effects, then pairs), "
        "simulate logs, diagnose them blind, and score: top-1 rate, confusion matrix, fitted "
        "vs true values, held-out gap left.",
    )
    p.add_argument("--draws", type=int, default=11, help="single-effect draws (default 11)")
    p.add_argument("--pairs", type=int, default=3, help="pair draws (default 3)")
    p.add_argument("--trials", type=int, default=6, help="trials per draw (default 6)")
    p.add_argument("--seed", type=int, default=0, help="seed of the draws")
    p.add_argument("--grad-steps", type=int, default=0, help="as for diagnose (default 0)")
    p.add_argument("--out", required=True, help="folder for selfcheck.json and selfcheck.md")
    p.set_defaults(_gap=_selfcheck)

    p = sub.add_parser("adapt", help="the observation mapper and fine-tuning (paper, stage 2)")
    mod = _adapt_module()
    if mod is not None:
        mod.add_arguments(p)
    p.set_defaults(_gap=_adapt)


def _simulate(args) -> int:
    from jaxiil.reality import simulate, trials
    from jaxiil.reality.effects import effects_from_yaml, parse_effects

    if args.effects_file and args.effects:
        raise InputError("--effects and --effects-file: give one of them")
    if args.effects_file:
        effects = effects_from_yaml(args.effects_file, seed=args.seed)
    else:
        effects = parse_effects(args.effects, seed=args.seed)
    if args.seconds is not None and not 0.4 <= args.seconds <= 60.0:
        raise InputError(f"--seconds: between 0.4 and 60, got {args.seconds}")
    cfg = trials.trial_config(seconds=args.seconds or trials.TRIAL_SECONDS)
    print(f"jaxiil gap simulate: {args.trials} trials, effects {effects.describe()}", flush=True)
    paths = simulate.write_logs(args.out, effects, args.trials, args.seed, cfg)
    print(f"wrote {len(paths)} trial logs to {args.out}")
    return 0


def _diagnose(args) -> int:
    from jaxiil.reality import diagnose, replay, report
    from jaxiil.reality.effects import NAMES

    if args.grad_steps < 0:
        raise InputError(f"--grad-steps: must be >= 0, got {args.grad_steps}")
    if args.max_combined is not None and args.max_combined < 1:
        raise InputError(f"--max-combined: must be >= 1, got {args.max_combined}")
    candidates = NAMES
    if args.effects:
        candidates = tuple(c.strip() for c in args.effects.split(",") if c.strip())
    trials = replay.load_trials(args.logs)
    print(f"jaxiil gap diagnose: {trials.n} trials from {args.logs}", flush=True)
    rep, extras = diagnose.diagnose(
        trials,
        grad_steps=args.grad_steps,
        candidates=candidates,
        progress=_progress(),
        max_combined=args.max_combined or diagnose.MAX_COMBINED,
    )
    paths = report.write_report(args.out, rep, extras, trials)
    print(rep["selected"]["verdict"])
    print("wrote " + ", ".join(str(p) for p in paths))
    return 0


def _selfcheck(args) -> int:
    from jaxiil.reality import selfcheck

    res = selfcheck.run_selfcheck(
        args.out,
        draws=args.draws,
        pairs=args.pairs,
        n_trials=args.trials,
        seed=args.seed,
        grad_steps=args.grad_steps,
        progress=_progress(),
    )
    print(res["summary"])
    return 0 if res["floors_met"] else 1


def _adapt(args) -> int:
    mod = _adapt_module()
    if mod is None:
        raise InputError("gap adapt is not available yet (jaxiil.reality.adapt_command is missing)")
    return int(mod.run(args) or 0)


def _progress():
    import time

    t0 = time.time()

    def show(msg: str) -> None:
        print(f"  [{time.time() - t0:6.0f} s] {msg}", file=sys.stderr, flush=True)

    return show


def run(args) -> int:
    return args._gap(args)
