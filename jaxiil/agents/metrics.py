"""Training metrics: a CSV log that survives a resume, the progress-bar summary and the plot.

The CSV has one row per iteration with a fixed header. On resume the rows after the restored
checkpoint's iteration (written by the killed run, and about to be recomputed) are dropped, so
the file reads as one uninterrupted run.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import Any

from jaxiil.atomic import atomic_open, atomic_path

BASE_COLUMNS = ("iteration", "env_steps", "updates", "wall_s", "env_steps_per_s", "updates_per_s")
EPISODE_COLUMNS = (
    "episodes",
    "return",
    "success",
    "encounter",
    "coverage",
    "episode_length",
    "blowups",
    "nan_actions",
)
UPDATE_COLUMNS = (
    "critic_loss",
    "q",
    "target_q",
    "actor_loss",
    "actor_grasp_loss",
    "actor_exploration_loss",
    "entropy",
    "alpha",
    "alpha_loss",
    "exploration_share",
    "exploration_assigned",
    "grasp_weight",  # Eq. 1's lambda_grasp in force, with a grasp decay only (iil.grasp_decay)
    "actor_imitation_loss",  # grasp guide runs only (jaxiil.agents.guide)
    "imitated_share",
    "actor_anchor_loss",  # anchored fine-tuning only (finetune.anchor_weight)
    "anchored_share",
    "phase_reading_loss",  # the phase head's runs only (iil.phase_reading_weight)
    "phase_read_before",  # share of the steps before / from the first contact read right
    "phase_read_after",
    "guide_episodes",  # episodes of the envs the guide teaches, and their success rate
    "guide_success",
)
EVAL_COLUMNS = tuple(f"eval_{k}" for k in EPISODE_COLUMNS)
# the same evaluation of the actor's moving average, on the same envs (sac.actor_average_decay)
EVAL_AVERAGE_COLUMNS = tuple(f"eval_average_{k}" for k in EPISODE_COLUMNS)
COLUMNS = BASE_COLUMNS + EPISODE_COLUMNS + UPDATE_COLUMNS + EVAL_COLUMNS + EVAL_AVERAGE_COLUMNS


class CsvLog:
    """Append-only CSV of per-iteration metrics (missing values left empty)."""

    def __init__(self, path: str | Path, resume_from: int | None = None):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        rows: list[dict[str, str]] = []
        if resume_from is not None and self.path.exists():
            with self.path.open(newline="") as f:
                rows = [r for r in csv.DictReader(f) if int(r["iteration"]) <= resume_from]
        # rewrite (atomically) so the file holds exactly the rows up to the restored iteration
        with atomic_open(self.path, "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=COLUMNS)
            writer.writeheader()
            writer.writerows(rows)
        self._file = self.path.open("a", newline="")
        self._writer = csv.DictWriter(self._file, fieldnames=COLUMNS, extrasaction="ignore")

    def write(self, row: dict[str, Any]) -> None:
        self._writer.writerow({k: _fmt(v) for k, v in row.items()})
        self._file.flush()

    def close(self) -> None:
        self._file.close()


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return "" if math.isnan(v) else f"{v:.6g}"
    return str(v)


def read_csv(path: str | Path) -> dict[str, list[float]]:
    """Columns of a metrics CSV as float lists (NaN where empty)."""
    with Path(path).open(newline="") as f:
        rows = list(csv.DictReader(f))
    return {
        k: [float(r[k]) if r.get(k) not in (None, "") else math.nan for r in rows] for k in COLUMNS
    }


def postfix(row: dict[str, Any]) -> dict[str, str]:
    """The progress bar's summary of an iteration."""
    out = {}
    for key, name, fmt in (
        ("env_steps_per_s", "sps", ".0f"),
        ("updates_per_s", "ups", ".0f"),
        ("return", "ret", ".3g"),
        ("coverage", "cov", ".2f"),
        ("encounter", "enc", ".2f"),
        ("success", "succ", ".2f"),
        ("eval_success", "eval", ".2f"),
    ):
        v = row.get(key)
        if isinstance(v, float) and not math.isnan(v):
            out[name] = format(v, fmt)
    return out


def plot_curves(csv_path: str | Path, out_path: str | Path, title: str = "") -> Path:
    """Plot the training curves of a metrics CSV into a PNG (written atomically)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    data = read_csv(csv_path)
    x = data["env_steps"]
    panels = (
        ("return", ("return", "eval_return", "eval_average_return")),
        # the eval_average_* curves only where the run keeps a moving average of the actor
        (
            "rates",
            (
                "success",
                "encounter",
                "coverage",
                "eval_success",
                "eval_coverage",
                "eval_average_success",
            ),
        ),
        ("critic", ("critic_loss",)),
        ("actor", ("actor_grasp_loss", "actor_exploration_loss")),
        ("temperature", ("alpha",)),
        ("entropy", ("entropy",)),
    )
    fig, axes = plt.subplots(2, 3, figsize=(13, 7))
    for ax, (name, keys) in zip(axes.flat, panels, strict=True):
        for key in keys:
            pts = [(a, b) for a, b in zip(x, data[key], strict=True) if not math.isnan(b)]
            if pts:
                ax.plot(*zip(*pts, strict=True), label=key, marker="." if "eval" in key else None)
        ax.set_title(name)
        ax.set_xlabel("env steps")
        ax.legend(fontsize=7)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    out_path = Path(out_path)
    with atomic_path(out_path, ".png") as tmp:
        fig.savefig(tmp, dpi=90)
    plt.close(fig)
    return out_path
