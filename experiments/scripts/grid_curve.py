"""Grid success against training iterations, over seeds: does a method still improve with more
training? (docs/results.md, session 26).

Reads the JSON that `grid_checkpoints.py --save FILE` writes (a run's grid counts at each of its
newest checkpoints) for several runs, groups them by a label, and gives for each label and each
window of `--window` iterations the lifts pooled over its checkpoints and seeds, with the 95 %
Wilson interval of the placements' noise (the checkpoints of one run are not independent
samples; the interval says how sure the pooled mean is of these placements, not of the
method). `--plot` draws each seed's per-checkpoint success and the mean over seeds. A file
written with `grid_checkpoints.py --average K --each` also brings the curve of the actor
averaged over K checkpoints, under the label `LABEL, mean of K`.

Each argument is LABEL:FILE. Files of one label and one seed (the run folder's `-sN` suffix) are
merged, so that a run resumed into a longer one (the same first iterations, bit for bit) can
bring the grid of its early checkpoints from the shorter run's file:

    python experiments/scripts/grid_curve.py long:runs/gridck10-tg-s1.json \\
        long:runs/grid-tglong-s1.json ... [--window 875] [--plot curve.png] [--json]
"""

from __future__ import annotations

import argparse
import json
import re
from pathlib import Path

from jaxiil.analysis.maps import proportion


def seed_of(run: str) -> str:
    """The seed suffix of a run folder (`.../tg-s3` -> `s3`), else the folder's name."""
    name = Path(run).name
    m = re.search(r"-(s\d+)$", name)
    return m.group(1) if m else name


def merge(entries: list[tuple[str, dict]]) -> dict[str, dict[str, dict[int, dict]]]:
    """label -> seed -> {checkpoint step: counts}, from (label, grid_checkpoints result) pairs.

    Raises:
      ValueError: one label's seed holds a checkpoint twice with different counts (two files
        that are not the same run).
    """
    out: dict[str, dict[str, dict[int, dict]]] = {}
    for label, result in entries:
        rows = out.setdefault(label, {}).setdefault(seed_of(result["run"]), {})
        for step, counts in result["checkpoints"].items():
            step = int(step)
            if step in rows and rows[step] != counts:
                raise ValueError(
                    f"{label}, seed {seed_of(result['run'])}: checkpoint {step} has two different "
                    f"grid counts ({rows[step]} and {counts}): not one run"
                )
            rows[step] = counts
    return out


def with_averaged(entries: list[tuple[str, dict]]) -> list[tuple[str, dict]]:
    """The entries, and for each file holding `averaged` (grid_checkpoints.py --average K
    --each) one more entry labelled `LABEL, mean of K`: the checkpoint-averaged actor's
    counts, curved and pooled like the checkpoints'."""
    out = list(entries)
    for label, result in entries:
        if "averaged" in result:
            avg = result["averaged"]
            out.append((f"{label}, mean of {avg['k']}",
                        {"run": result["run"], "checkpoints": avg["checkpoints"]}))  # fmt: skip
    return out


def windows(by_seed: dict[str, dict[int, dict]], width: int) -> list[dict]:
    """Pooled lifts over the checkpoints in each window (lo, lo + width] of one label.

    Args:
      by_seed: seed -> {step: counts with `success`, `episodes`, `encounter`, `wrap`}.
      width: iterations a window spans.

    Returns:
      One dict a window that holds a checkpoint, oldest first: `lo`, `hi`, `checkpoints`,
      `seeds`, `success`, `episodes`, `wrap`, `encounter`, `rate`, `ci95`.
    """
    if width < 1:
        raise ValueError(f"window width {width}: must be positive")
    bins: dict[int, list[tuple[str, dict]]] = {}
    for seed, rows in by_seed.items():
        for step, counts in rows.items():
            bins.setdefault((step - 1) // width, []).append((seed, counts))
    out = []
    for b in sorted(bins):
        members = bins[b]
        k = sum(c["success"] for _, c in members)
        n = sum(c["episodes"] for _, c in members)
        p = proportion(k, n)
        out.append({
            "lo": b * width,
            "hi": (b + 1) * width,
            "checkpoints": len(members),
            "seeds": sorted({s for s, _ in members}),
            "success": k,
            "episodes": n,
            "encounter": sum(c["encounter"] for _, c in members),
            "wrap": sum(c["wrap"] for _, c in members),
            "rate": p["rate"],
            "ci95": [p["low"], p["high"]],
        })  # fmt: skip
    return out


def plot(merged: dict[str, dict[str, dict[int, dict]]], path: Path) -> None:
    """Each seed's per-checkpoint grid success (thin) and the mean over seeds (thick)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    for i, (label, by_seed) in enumerate(sorted(merged.items())):
        colour = f"C{i}"
        for rows in by_seed.values():
            steps = sorted(rows)
            ax.plot(steps, [rows[s]["success"] / rows[s]["episodes"] for s in steps],
                    color=colour, lw=0.6, alpha=0.5)  # fmt: skip
        common = sorted(set.intersection(*(set(r) for r in by_seed.values())))
        if common:
            mean = [
                sum(r[s]["success"] / r[s]["episodes"] for r in by_seed.values()) / len(by_seed)
                for s in common
            ]
            ax.plot(common, mean, color=colour, lw=2.0, label=f"{label} ({len(by_seed)} seeds)")
    ax.set_xlabel("iil iteration")
    ax.set_ylabel("grid success (lifted / episodes)")
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "files", nargs="+", metavar="LABEL:FILE", help="grid_checkpoints.py --save output"
    )
    ap.add_argument("--window", type=int, default=875, help="iterations a window spans")
    ap.add_argument("--plot", type=Path, help="write the curve to this PNG")
    ap.add_argument("--json", action="store_true", help="print the windows as JSON")
    args = ap.parse_args()
    entries = []
    for arg in args.files:
        label, sep, file = arg.partition(":")
        if not sep or not label or not file:
            raise SystemExit(f"{arg!r}: expected LABEL:FILE")
        try:
            entries.append((label, json.loads(Path(file).read_text())))
        except (OSError, json.JSONDecodeError) as err:
            raise SystemExit(
                f"{file}: cannot read a grid_checkpoints.py --save file ({err})"
            ) from None
    try:
        merged = merge(with_averaged(entries))
        table = {label: windows(by_seed, args.window) for label, by_seed in merged.items()}
    except (ValueError, KeyError) as err:
        raise SystemExit(f"grid_curve: {err}") from None
    if args.plot is not None:
        plot(merged, args.plot)
    if args.json:
        print(json.dumps(table, indent=2))
        return
    print("| label | iterations | checkpoints (seeds) | lifted | rate (95 % CI) | wraps / met |")
    print("| --- | --- | --- | --- | --- | --- |")
    for label, rows in table.items():
        for w in rows:
            print(
                f"| {label} | {w['lo'] + 1}-{w['hi']} | {w['checkpoints']} ({len(w['seeds'])}) "
                f"| {w['success']}/{w['episodes']} | {100 * w['rate']:.1f} % "
                f"({100 * w['ci95'][0]:.1f}-{100 * w['ci95'][1]:.1f}) "
                f"| {w['wrap']}/{w['encounter']} |"
            )


if __name__ == "__main__":
    main()
