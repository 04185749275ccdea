"""benchmarks/train_throughput.py on a toy task: it runs, and its figures are what it timed."""

import importlib.util
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def _benchmark():
    spec = importlib.util.spec_from_file_location(
        "train_throughput", ROOT / "benchmarks" / "train_throughput.py"
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_toy_benchmark_reports_the_medians_of_its_interleaved_timings(capsys):
    result = _benchmark().main(
        "--env point_mass --num-envs 4 --steps 2 --burn-in 2 --updates 1 --batch 4 --gru 8 "
        "--mlp 8 --iters 1 --min-seconds 0 --repeats 3".split()
    )
    assert result["env_step"] == "vmap"  # a toy has no batched step
    assert result["repeats"] == 3
    for key in ("iteration_s", "collect_s", "update_s"):
        runs = result["runs"][key]
        assert len(runs) == 3 and all(t > 0 for t in runs)
        assert result[key] == np.median(runs)
    assert result["env_steps_per_s"] == 4 * 2 / result["iteration_s"]
    assert abs(result["collect_share"] + result["update_share"] - 1.0) < 1e-12
    assert "full iteration" in capsys.readouterr().out  # the table, without --json
