"""Training curves of the CPU result runs side by side (paper Fig. 7C, D), and their numbers.

    python experiments/scripts/summarize_cpu.py --run IIP=/work/runs/cpu_iil-seed0 \
        --run RNN=/work/runs/cpu_rsac-seed0 --run MLP=/work/runs/cpu_mlp_sac-seed0 \
        --out /work/runs/cpu_results-seed0

Reads each run's `<stage>/metrics.csv` (jaxiil train) and draws, against the env steps of the
whole run (the IIP's exploration stage counted, so equal budgets line up): the grasp-stage
episode return in training (all envs' episodes ending in an iteration), and the evaluated
coverage and encounter rate. Writes `training_curves.png` and `training.json` into --out and
prints a markdown table of the final evaluations. Several runs of one name (seeds) give a mean
and a band of one standard deviation.
"""

from __future__ import annotations

import argparse
import csv
import json
from collections import defaultdict
from pathlib import Path

import numpy as np


def _stage_rows(run: Path, stage: str) -> list[dict]:
    path = run / stage / "metrics.csv"
    if not path.is_file():
        raise SystemExit(f"{path}: no metrics (is {run} a finished jaxiil train run?)")
    with path.open() as f:
        return list(csv.DictReader(f))


def _num(row: dict, key: str) -> float:
    v = row.get(key, "")
    return float(v) if v not in ("", None) else float("nan")


def curves(run: Path) -> dict:
    """The grasp (iil) stage's curves on the whole run's env-step axis."""
    offset = 0.0
    # the SAC ablations train the iil stage alone: no exploration stage to count
    explo = _stage_rows(run, "exploration") if (run / "exploration").is_dir() else []
    if explo:
        offset = _num(explo[-1], "env_steps")
    rows = _stage_rows(run, "iil")
    ended = [r for r in rows if _num(r, "episodes") > 0]
    evals = [r for r in rows if r.get("eval_episodes") not in ("", None)]
    done = run / "iil" / "complete.json"
    # a stopped run has no complete.json: its last evaluation in training stands in, marked
    final = (
        json.loads(done.read_text())["final_eval"]
        if done.is_file()
        else {
            k: v[-1] if v else float("nan")
            for k, v in {
                "return": [_num(r, "eval_return") for r in evals],
                "coverage": [_num(r, "eval_coverage") for r in evals],
                "encounter": [_num(r, "eval_encounter") for r in evals],
                "success": [_num(r, "eval_success") for r in evals],
            }.items()
        }
    )
    return {
        "exploration_env_steps": offset,
        "train": {
            "env_steps": [offset + _num(r, "env_steps") for r in ended],
            "return": [_num(r, "return") for r in ended],
            "encounter": [_num(r, "encounter") for r in ended],
            "coverage": [_num(r, "coverage") for r in ended],
        },
        "eval": {
            "env_steps": [offset + _num(r, "env_steps") for r in evals],
            "return": [_num(r, "eval_return") for r in evals],
            "coverage": [_num(r, "eval_coverage") for r in evals],
            "encounter": [_num(r, "eval_encounter") for r in evals],
            "success": [_num(r, "eval_success") for r in evals],
        },
        "final_eval": final,
        "complete": done.is_file(),
        "total_env_steps": offset + _num(rows[-1], "env_steps"),
        "wall_s": (_num(explo[-1], "wall_s") if explo else 0.0) + _num(rows[-1], "wall_s"),
    }


TRAIN_BINS = 40  # the training return's bins over the run (a few episodes end per iteration)


def binned(x: np.ndarray, y: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """Mean of y over each bin [edges[i], edges[i+1]) of x; NaN where a bin holds none."""
    idx = np.digitize(x, edges[1:-1])  # 0 .. len(edges) - 2
    out = np.full(len(edges) - 1, np.nan)
    for i in range(len(out)):
        sel = (idx == i) & np.isfinite(y)
        if sel.any():
            out[i] = y[sel].mean()
    return out


def _band(ax, runs: list[dict], part: str, key: str, label: str, colour) -> None:
    xs = [np.asarray(r[part]["env_steps"], float) for r in runs]
    ys = [np.asarray(r[part][key], float) for r in runs]
    if part == "train":  # one point per iteration is mostly noise: bin over the env steps
        edges = np.linspace(0.0, max(r["total_env_steps"] for r in runs), TRAIN_BINS + 1)
        ys = [binned(x, y, edges) for x, y in zip(xs, ys, strict=True)]
        xs = [0.5 * (edges[:-1] + edges[1:])] * len(runs)
        keep = np.all(np.isfinite(np.stack(ys)), axis=0)  # bins every run reached
        xs, ys = [x[keep] for x in xs], [y[keep] for y in ys]
    n = min(len(x) for x in xs)
    x, y = xs[0][:n], np.stack([v[:n] for v in ys])
    mean = y.mean(0)
    ax.plot(x, mean, "o-", ms=3, color=colour, label=f"{label} (n={len(runs)})")
    if len(runs) > 1:
        sd = y.std(0, ddof=1)
        ax.fill_between(x, mean - sd, mean + sd, color=colour, alpha=0.25, lw=0)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--run",
        action="append",
        required=True,
        metavar="NAME=DIR",
        help="a finished run (repeat a NAME for its other seeds)",
    )
    parser.add_argument("--out", required=True, metavar="DIR")
    args = parser.parse_args(argv)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from jaxiil.analysis.plots import save_figure
    from jaxiil.analysis.report import to_json
    from jaxiil.atomic import atomic_open

    by_name: dict[str, list[dict]] = defaultdict(list)
    for spec in args.run:
        name, _, path = spec.partition("=")
        if not path:
            raise SystemExit(f"--run {spec!r}: expected NAME=DIR")
        by_name[name].append(curves(Path(path)))
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.6))
    colours = plt.get_cmap("tab10")
    for i, (name, runs) in enumerate(by_name.items()):
        _band(axes[0], runs, "train", "return", name, colours(i))
        _band(axes[1], runs, "eval", "coverage", name, colours(i))
        _band(axes[2], runs, "eval", "encounter", name, colours(i))
    titles = (
        f"grasp-stage episode return (training, {TRAIN_BINS} bins)",
        "evaluated coverage (env cells)",
        "evaluated P(encounter)",
    )
    for ax, title in zip(axes, titles, strict=True):
        ax.set_title(title, fontsize=10)
        ax.set_xlabel("env steps of the whole run")
        ax.ticklabel_format(axis="x", style="sci", scilimits=(3, 3))
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    save_figure(fig, out / "training_curves.png")
    with atomic_open(out / "training.json", "w") as f:
        json.dump(to_json(dict(by_name)), f, indent=1)
    print(
        "| policy | runs | env steps | wall (min) | final eval return | coverage | "
        "P(encounter) | success | complete |"
    )
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for name, runs in by_name.items():
        fe = {k: np.mean([r["final_eval"][k] for r in runs]) for k in runs[0]["final_eval"]}
        print(
            f"| {name} | {len(runs)} | {runs[0]['total_env_steps']:.0f} | "
            f"{np.mean([r['wall_s'] for r in runs]) / 60:.1f} | {fe['return']:.2f} | "
            f"{fe['coverage']:.3f} | {fe['encounter']:.3f} | {fe['success']:.3f} | "
            f"{all(r['complete'] for r in runs)} |"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
