"""The diagnosis's outputs: report.json, a readable report.md and figures (matplotlib, Agg).

Figures: `orientations.png` (logged vs nominal vs selected-model orientation of each sensor
over a held-out trial: the tilt of its axis d3 from the vertical and its heading), `where.png`
(the gap's breakdown by sensor, regime and action), `ranking.png` (held-out gap after each
candidate, with the nominal gap).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from jaxiil.atomic import atomic_open, atomic_path


def _fmt(v, digits=2) -> str:
    return "n/a" if v is None else f"{v:.{digits}f}"


def markdown(rep: dict) -> str:
    """report.md's text from report.json's content."""
    w = rep["where"]
    lines = [
        "# Sim-to-real gap diagnosis",
        "",
        f"{rep['n_trials']} trials ({', '.join(rep['sources'])}); train on "
        f"{len(rep['split']['train'])}, score on {len(rep['split']['test'])} held out.",
        "",
        f"**Verdict:** {rep['selected']['verdict']}.",
        "",
        f"Nominal held-out gap: **{rep['gap_nominal_deg']:.2f} deg** "
        f"(± {rep['gap_nominal_std']:.2f}, bootstrap over trials), per sensor base to tip: "
        + ", ".join(f"{v:.2f}" for v in rep["gap_nominal_per_sensor_deg"])
        + " deg.",
        "",
    ]
    if rep["notes"]:
        lines += ["Notes:", ""] + [f"- {n}" for n in rep["notes"]] + [""]
    lines += [
        "## Where (nominal replay, all trials)",
        "",
        "| sensor | gap (deg) | rms x | rms y | rms z |",
        "| --- | --- | --- | --- | --- |",
    ]
    ax = w["by_axis_rms_deg"]
    for s in range(4):
        lines.append(
            f"| IMU {s} | {w['by_sensor_deg'][s]:.2f} | {ax['x'][s]:.2f} | {ax['y'][s]:.2f} | "
            f"{ax['z'][s]:.2f} |"
        )
    lines += ["", "| regime | gap (deg) |", "| --- | --- |"]
    lines += [f"| {k} | {_fmt(v)} |" for k, v in w["by_regime_deg"].items()]
    lines += ["", "| action of the step before | gap (deg) |", "| --- | --- |"]
    lines += [f"| {k} | {_fmt(v)} |" for k, v in w["by_action_deg"].items()]
    st = w["steps"]
    lines += [
        "",
        f"Steps: {st['total']} logged, {st['contact']} in contact (in the replay), "
        f"{st['moving']} moving. Frequencies: the error rotation's 1 s moving average (low) "
        "and the rest (high), rms.",
        "",
        "## Which (each candidate fitted on the train trials, scored held out)",
        "",
        "| rank | effect | fitted | ± (bootstrap) | held-out gap (deg) | shrink | method |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for i, r in enumerate(rep["ranking"], 1):
        lines.append(
            f"| {i} | {r['effect']} | {r['fitted']:.3g} {r['unit']} | {_fmt(r['fitted_std'], 3)}"
            f" | {r['gap_after_deg']:.2f} ± {r['gap_after_std']:.2f} | {r['shrink']:.2f} | "
            f"{r['method']} |"
        )
    sel = rep["selected"]
    lines += [
        "",
        "## Selected combination (greedy)",
        "",
        (
            ", ".join(f"{e['effect']} = {e['fitted']:.3g} {e['unit']}" for e in sel["effects"])
            or "none"
        )
        + f": held-out gap {sel['gap_deg']:.2f} deg (shrink {sel['shrink']:.2f}); per sensor "
        + ", ".join(f"{v:.2f}" for v in sel["per_sensor_deg"])
        + " deg.",
        "",
        f"{rep['simulated_trials']} trial replays simulated in {rep['seconds']:.0f} s.",
        "",
        "Figures: orientations.png, where.png, ranking.png.",
        "",
    ]
    return "\n".join(lines)


def _tilt_heading(r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Tilt of each sensor's d3 from the downward vertical and its heading, degrees."""
    d3 = r[..., :, 2]  # third column of R: the sensor's z axis in the world
    tilt = np.degrees(np.arccos(np.clip(-d3[..., 2], -1.0, 1.0)))
    heading = np.degrees(np.arctan2(d3[..., 1], d3[..., 0]))
    return tilt, heading


def figures(out: Path, rep: dict, extras: dict, dt: float) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    real, nom, sel = extras["real_obs"][0], extras["nominal_obs"][0], extras["selected_obs"][0]
    k = int(extras["mask"][0].sum())
    t = np.arange(k) * dt
    fig, axes = plt.subplots(2, 4, figsize=(14, 5.5), sharex=True)
    for s in range(4):
        for series, style, label in (
            (real, "k-", "log"),
            (nom, "C0--", "nominal"),
            (sel, "C3:", "selected model"),
        ):
            tilt, heading = _tilt_heading(series[:k, s])
            axes[0, s].plot(t, tilt, style, label=label)
            axes[1, s].plot(t, heading, style, label=label)
        axes[0, s].set_title(f"IMU {s}")
        axes[1, s].set_xlabel("t (s)")
    axes[0, 0].set_ylabel("tilt of d3 (deg)")
    axes[1, 0].set_ylabel("heading of d3 (deg)")
    axes[0, 0].legend(fontsize=8)
    fig.suptitle("a held-out trial: logged vs simulated orientation")
    fig.tight_layout()
    paths.append(_save(fig, out / "orientations.png"))

    w = rep["where"]
    fig, axes = plt.subplots(1, 3, figsize=(14, 4))
    axes[0].bar([f"IMU {i}" for i in range(4)], w["by_sensor_deg"])
    axes[0].set_ylabel("nominal gap (deg)")
    axes[0].set_title("by sensor")
    reg = {k: v for k, v in w["by_regime_deg"].items() if v is not None}
    axes[1].bar(list(reg), list(reg.values()))
    axes[1].set_title("by regime")
    axes[1].tick_params(axis="x", rotation=45)
    act = {k: v for k, v in w["by_action_deg"].items() if v is not None}
    axes[2].bar(list(act), list(act.values()))
    axes[2].set_title("by action")
    axes[2].tick_params(axis="x", rotation=45)
    fig.tight_layout()
    paths.append(_save(fig, out / "where.png"))

    fig, ax = plt.subplots(figsize=(8, 4))
    names = [r["effect"] for r in rep["ranking"]]
    gaps = [r["gap_after_deg"] for r in rep["ranking"]]
    errs = [r["gap_after_std"] for r in rep["ranking"]]
    ax.barh(names[::-1], gaps[::-1], xerr=errs[::-1])
    ax.axvline(rep["gap_nominal_deg"], color="k", linestyle="--", label="nominal")
    ax.set_xlabel("held-out gap after fitting the effect (deg)")
    ax.legend()
    fig.tight_layout()
    paths.append(_save(fig, out / "ranking.png"))
    return paths


def _save(fig, path: Path) -> Path:
    import matplotlib.pyplot as plt

    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=90)
    plt.close(fig)
    return path


def write_report(out, rep: dict, extras: dict, trials) -> list[Path]:
    """Write report.json, report.md and the figures into the folder `out`."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    with atomic_open(out / "report.json", "w") as f:
        json.dump(rep, f, indent=1)
    with atomic_open(out / "report.md", "w") as f:
        f.write(markdown(rep))
    paths = [out / "report.json", out / "report.md"]
    paths += figures(out, rep, extras, trials.cfg.task.control_dt)
    return paths
