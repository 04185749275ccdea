"""`python -m jaxiil.deploy`: run a policy on the robot and log the trial (docs/deploy.md).

Imports numpy, pyserial, dynamixel-sdk and pyyaml only, never JAX.

Exit codes: 0 the trial completed; 2 bad input (config, policy, paths); 3 a hardware fault ended
or prevented the trial; 130 Ctrl-C ended it. In every case the tendons are released and what was
measured is in the trial log.
"""

from __future__ import annotations

import argparse
import logging
import sys
import time
from pathlib import Path

from ..errors import InputError

PROG = "python -m jaxiil.deploy"


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog=PROG,
        description=(
            "Run an exported policy (policy.npz) on the soft arm: calibrate the IMUs, run the "
            "policy for the trial's duration, lift, release, and write the trial log (.npz, with "
            "a crash-safe .jsonl journal beside it)."
        ),
    )
    p.add_argument("--policy", help="the exported policy (.npz, docs/policy_format.md)")
    p.add_argument("--config", help="the robot config (YAML, see experiments/robot.yaml)")
    p.add_argument("--out", help="trial log to write (default: <trial.out_dir>/trial-<time>.npz)")
    p.add_argument("--object", default=None, help="name of the object, kept in the log's meta")
    p.add_argument(
        "--duration", type=float, default=None, help="override trial.duration_s (seconds)"
    )
    p.add_argument(
        "--check",
        action="store_true",
        help="only check the config and the policy, touch no hardware",
    )
    p.add_argument(
        "--recover",
        metavar="JOURNAL",
        help="write the trial log of a crashed trial from its .jsonl journal, and exit",
    )
    p.add_argument("-v", "--verbose", action="store_true", help="log every command")
    return p


def _run(args) -> int:
    # imported here so that --help is instant and a bad argument is reported first
    from dataclasses import replace

    from .config import load_config
    from .journal import recover_journal
    from .loop import run_trial
    from .policy import NumpyPolicy

    if args.recover:
        out = recover_journal(args.recover, args.out)
        print(f"recovered trial log: {out}")
        return 0
    if not args.policy or not args.config:
        raise InputError("--policy and --config are required (or --recover JOURNAL)")
    cfg = load_config(args.config)
    if args.duration is not None:
        if not args.duration > 0:
            raise InputError(f"--duration must be > 0, got {args.duration}")
        cfg = replace(cfg, trial=replace(cfg.trial, duration_s=args.duration))
    policy = NumpyPolicy.from_file(args.policy)
    if args.check:
        print(
            f"config {args.config} and policy {args.policy} are fine "
            f"(GRU {policy.header['gru_sizes']}, mapper: {policy.has_mapper}, "
            f"phase gate: {policy.header.get('phase_gate', False)})"
        )
        return 0
    if args.out:
        out = Path(args.out)
    else:
        out = Path(cfg.trial.out_dir) / time.strftime("trial-%Y%m%d-%H%M%S.npz")
    if not out.parent.is_dir():
        try:
            out.parent.mkdir(parents=True)
        except OSError as err:
            raise InputError(f"cannot create the output folder {out.parent} ({err})") from None
    meta = {"object": args.object, "policy_file": str(args.policy)}
    result = run_trial(cfg, policy, out, meta=meta)
    print(
        f"trial: {result.reason}; {result.steps} control steps; log {result.trial_path}; "
        f"journal {result.journal_path}"
    )
    if result.completed:
        return 0
    return 130 if "Ctrl-C" in result.reason else 3


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.INFO,
        format="%(asctime)s %(name)s %(levelname)s %(message)s",
    )
    from .faults import HardwareFault

    try:
        return _run(args)
    except InputError as err:
        print(f"{PROG}: error: {err}", file=sys.stderr)
        return 2
    except HardwareFault as err:
        print(f"{PROG}: hardware fault: {err}", file=sys.stderr)
        return 3
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
