"""Loading an experiment script (experiments/scripts/NAME.py) as a module, for the tests of
its pure parts (the scripts themselves need trained runs)."""

import importlib.util
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def load_script(name: str):
    """experiments/scripts/`name`.py, imported afresh."""
    path = ROOT / "experiments" / "scripts" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module
