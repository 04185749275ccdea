"""The `jaxiil` command: one subcommand per job, each in the module that owns the job.

Each subcommand module provides `add_arguments(parser)` and `run(args) -> int`. A command
module imports nothing heavy at module level (JAX is imported inside `run`), so `jaxiil --help`
stays fast and a bad argument is reported before JAX starts.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from jaxiil.errors import InputError

# subcommand -> (module, one-line help)
_COMMANDS: dict[str, tuple[str, str]] = {
    "rod-sim": ("jaxiil.rod.command", "simulate one rod scenario (YAML) and save its trajectory"),
    "train": (
        "jaxiil.agents.command",
        "train the exploration policy, then the IIP with IIL (checkpoints, --resume)",
    ),
    "export": (
        "jaxiil.agents.export_command",
        "write a run's newest actor as policy.npz for the numpy deploy path",
    ),
    "render": (
        "jaxiil.arm.render",
        "an episode of the blind-grasp env as a picture (.png) or an animation (.gif)",
    ),
    "eval": (
        "jaxiil.analysis.eval_command",
        "success, encounter and wrap maps over the workspace from episode records",
    ),
    "analyze": (
        "jaxiil.analysis.analyze_command",
        "interaction analyses (actions, encounters, latent probe, wrapping modes)",
    ),
    "gap": (
        "jaxiil.reality.gap_command",
        "sim-to-real gap: reality-model trial logs, diagnose a gap, self-check, adapt",
    ),
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="jaxiil",
        description="Blind whole-arm grasping with a soft arm: simulate, train, evaluate, deploy.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name, (module, help_text) in _COMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        p.set_defaults(_module=module)
        importlib.import_module(module).add_arguments(p)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(importlib.import_module(args._module).run(args) or 0)
    except InputError as err:
        print(f"jaxiil {args.command}: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"jaxiil {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
