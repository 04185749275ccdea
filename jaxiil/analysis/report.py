"""report.md and metrics.json: atomic writes and the Markdown rendering of the metrics.

`metrics.json` holds one section per pipeline (`eval`, `analyze`); a pipeline replaces its own
section and keeps the other, so both can share one output folder. `report.md` is always rendered
from the whole merged metrics, so it never disagrees with them.
"""

from __future__ import annotations

import json
import math
import os
from typing import Any

import numpy as np

from jaxiil.atomic import atomic_open

REPORT_NAME = "report.md"
METRICS_NAME = "metrics.json"


def to_json(value: Any) -> Any:
    """Numpy scalars and arrays to plain Python; NaN and inf to None (JSON has neither)."""
    if isinstance(value, dict):
        return {str(k): to_json(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [to_json(v) for v in value]
    if isinstance(value, np.ndarray):
        return to_json(value.tolist())
    if isinstance(value, np.bool_ | bool):
        return bool(value)
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.floating | float):
        v = float(value)
        return v if math.isfinite(v) else None
    return value


def write_text_atomic(path: str | os.PathLike, text: str) -> None:
    """Write `text` to `path` via a temporary file in the same folder and a rename."""
    with atomic_open(path, "w", encoding="utf-8") as f:
        f.write(text)


def update_outputs(out_dir: str | os.PathLike, section: str, data: dict) -> dict:
    """Replace `section` of out_dir/metrics.json, then re-render out_dir/report.md.

    Returns:
      The merged metrics.
    """
    out_dir = os.fspath(out_dir)
    path = os.path.join(out_dir, METRICS_NAME)
    merged: dict = {}
    if os.path.isfile(path):
        try:
            with open(path, encoding="utf-8") as f:
                old = json.load(f)
            if isinstance(old, dict):
                merged = old
        except (OSError, json.JSONDecodeError):
            # an unreadable old file is replaced rather than trusted
            merged = {}
    merged[section] = to_json(data)
    write_text_atomic(path, json.dumps(merged, indent=2, sort_keys=False, allow_nan=False) + "\n")
    write_text_atomic(os.path.join(out_dir, REPORT_NAME), render_report(merged))
    return merged


def _f(x: Any, digits: int = 3) -> str:
    if x is None:
        return "–"
    if isinstance(x, float):
        return f"{x:.{digits}f}"
    return str(x)


def _rate(r: dict) -> str:
    if r.get("n", 0) == 0:
        return "– (n = 0)"
    return f"{_f(r['rate'])} [{_f(r['low'])}, {_f(r['high'])}] ({r['k']}/{r['n']})"


def _table(header: list[str], rows: list[list[str]]) -> list[str]:
    # a bare "|" inside a cell (as in "P(wrap | encounter)") would split the cell
    header = [h.replace("|", "\\|") for h in header]
    rows = [[c.replace("|", "\\|") for c in row] for row in rows]
    lines = ["| " + " | ".join(header) + " |", "| " + " | ".join("---" for _ in header) + " |"]
    lines += ["| " + " | ".join(row) + " |" for row in rows]
    return lines


def _synthetic_warning(meta_list: list[dict]) -> list[str]:
    if any(m.get("synthetic") for m in meta_list):
        return [
            "> **Synthetic test data** (`jaxiil.analysis.synthetic`): these numbers show the "
            "layout and check the analyses; they are not results.",
            "",
        ]
    return []


def _render_eval(ev: dict) -> list[str]:
    out = ["## Evaluation over the workspace", ""]
    out += _synthetic_warning([c["meta"] for c in ev["conditions"].values()])
    out += ["Rates with 95% Wilson intervals (k/n).", ""]
    rows = []
    for name, c in ev["conditions"].items():
        r = c["rates"]
        size, mass = c["meta"].get("object_radius"), c["meta"].get("object_mass")
        rows.append(
            [
                name,
                c["meta"]["policy"],
                c["meta"]["object"],
                "–" if size is None else f"{size * 100:.1f}",
                "–" if mass is None else f"{mass * 1000:.0f}",
                str(c["n_episodes"]),
                _rate(r["success"]),
                _rate(r["encounter"]),
                _rate(r["wrap_given_encounter"]),
            ]
        )
    out += _table(
        [
            "condition",
            "policy",
            "object",
            "radius (cm)",
            "mass (g)",
            "episodes",
            "success",
            "P(encounter)",
            "P(wrap | encounter)",
        ],
        rows,
    )
    out.append("")
    for name, c in ev["conditions"].items():
        out += [
            f"Cell rates of **{name}** (success; rows from y_max down to y_min, "
            f"{c['grid'][0]} × {c['grid'][1]} cells):",
            "",
            "```",
        ]
        for row in reversed(c["cells"]["success"]):
            out.append(" ".join("  –  " if v is None else f"{v:5.2f}" for v in row))
        out += ["```", ""]
    if ev.get("marks"):
        out += ["Real-robot trials (marks on the success map):", ""]
        out += _table(
            ["condition", "trials", "success rate"],
            [[n, str(m["n"]), _f(m["success_rate"])] for n, m in ev["marks"].items()],
        )
        out.append("")
    if ev.get("coverage"):
        out += [
            f"Workspace coverage rate (tip, {ev['coverage_grid'][0]} × "
            f"{ev['coverage_grid'][1]} cells), mean ± sd over episodes:",
            "",
        ]
        out += _table(
            ["policy", "episodes", "coverage rate", "before the encounter"],
            [
                [n, str(c["n"]), f"{_f(c['mean'])} ± {_f(c['sd'])}", _f(c["pre_encounter_mean"])]
                for n, c in ev["coverage"].items()
            ],
        )
        out.append("")
    for name, rows in (ev.get("coverage_over_training") or {}).items():
        out += [f"Coverage rate of **{name}** over training:", ""]
        out += _table(
            ["step", "episodes", "coverage rate"],
            [[str(r["step"]), str(r["n"]), _f(r["coverage"])] for r in rows],
        )
        out.append("")
    out += [f"![{f}]({f})" for f in ev["figures"]] + [""]
    return out


def _render_analyze(an: dict) -> list[str]:
    meta = an["meta"]
    out = ["## Interaction analyses", ""]
    out += _synthetic_warning([meta])
    out += [
        f"Policy **{meta['policy']}**, object **{meta['object']}**, checkpoint "
        f"{_f(meta.get('checkpoint_step'))}; {an['n_episodes']} episodes, "
        f"{an['n_encountered']} with an encounter.",
        "",
    ]
    r = an["rates"]
    out += _table(
        ["success", "P(encounter)", "P(wrap | encounter)", "P(success | wrap)"],
        [
            [
                _rate(r["success"]),
                _rate(r["encounter"]),
                _rate(r["wrap_given_encounter"]),
                _rate(r["success_given_wrap"]),
            ]
        ],
    )
    out.append("")

    out += ["### Actions before and after the first encounter", ""]
    div = an["action_divergence"]
    if "skipped" in div:
        out += [f"Skipped: {div['skipped']}", ""]
    else:
        ci = div.get("ci")
        ci_text = (
            (
                f" (95% bootstrap CI over episodes, {_f(ci['low'])}–{_f(ci['high'])}, "
                f"{ci['n_resamples']} resamples)"
            )
            if ci
            else ""
        )
        out += [
            f"Mean Jensen–Shannon divergence (bits) of the pre- and post-encounter action "
            f"KDEs: **{_f(div['mean'])}**{ci_text}.",
            "",
        ]
        out += _table(list(div["per_dimension"]), [[_f(v) for v in div["per_dimension"].values()]])
        out.append("")
    d = an["action_displacement"]
    if "skipped" in d:
        out += [f"Displacement skipped: {d['skipped']}", ""]
    else:
        out += [
            f"Median pre-to-post action displacement (‖mean of {d['window_steps']} steps after "
            f"− mean of {d['window_steps']} before‖): **{_f(d['median'], 2)}** "
            f"(IQR {_f(d['q25'], 2)}–{_f(d['q75'], 2)}, n = {d['n']}).",
            "",
        ]

    out += ["### When and where encounters happen", ""]
    t, loc = an["encounter_time_s"], an["encounter_location"]
    out += _table(
        ["", "median", "IQR", "n"],
        [
            [
                "first-encounter time (s)",
                _f(t["median"], 1),
                f"{_f(t['q25'], 1)}–{_f(t['q75'], 1)}",
                str(t["n"]),
            ],
            [
                "arm location (arc-length fraction)",
                _f(loc["median"], 2),
                f"{_f(loc['q25'], 2)}–{_f(loc['q75'], 2)}",
                str(loc["n"]),
            ],
        ],
    )
    out.append("")
    if an.get("encounter_regions"):
        out += _table(
            list(an["encounter_regions"]), [[str(v) for v in an["encounter_regions"].values()]]
        )
        out.append("")

    imu = an.get("imu_rotation_after_window_deg")
    if imu:
        out += [
            f"IMU rotation (deg, median) {an['action_displacement'].get('window_steps', '')} "
            "steps after the encounter, relative to the pose just before it, by where the "
            "first contact was:",
            "",
        ]
        out += _table(
            ["first contact at", "IMU 1 (base)", "IMU 2", "IMU 3", "IMU 4 (tip)"],
            [[region] + [_f(v, 1) for v in vals] for region, vals in imu.items()],
        )
        out.append("")
    out += ["### Latent state around the encounter", ""]
    p = an["latent_probe"]
    if "skipped" in p:
        out += [f"Skipped: {p['skipped']}", ""]
    else:
        out += [
            f"Linear logistic probe, pre- vs post-encounter latent states, trained on "
            f"{p['n_train_episodes']} episodes and scored on {p['n_test_episodes']} held-out "
            f"episodes: accuracy **{_f(p['accuracy'])}**, AUC **{_f(p['auc'])}** "
            f"(balanced accuracy {_f(p['balanced_accuracy'])}; majority-class chance "
            f"{_f(p['chance'])}).",
            "",
        ]

    out += ["### Wrapping modes", ""]
    m = an["modes"]
    if "skipped" in m:
        out += [f"Skipped: {m['skipped']}", ""]
    else:
        out += [
            f"K-means on post-encounter whole-arm geometry and contact-force evolution "
            f"({m['window_steps']} steps from the encounter, {m['n_times']} instants; no task "
            f"variables). Number of modes by maximum silhouette over k = "
            f"{min(map(int, m['silhouette']))}..{max(map(int, m['silhouette']))}: **{m['k']}**.",
            "",
        ]
        if m["k"] == max(map(int, m["silhouette"])):
            out += [
                "Note: the best k is the largest tried; a wider `k_range` may find more modes.",
                "",
            ]
        out += _table(
            ["k"] + list(m["silhouette"]),
            [["silhouette"] + [_f(v) for v in m["silhouette"].values()]],
        )
        out.append("")
        out += _table(
            [
                "mode",
                "episodes",
                "success rate",
                "direction",
                "median contact location",
                "representative episode",
            ],
            [
                [
                    str(x["mode"]),
                    str(x["count"]),
                    _f(x["success_rate"]),
                    x["direction"],
                    _f(x["encounter_location"], 2),
                    str(x["representative_episode"]),
                ]
                for x in m["modes"]
            ],
        )
        out.append("")

    cps = an.get("checkpoints")
    if cps:
        out += ["### Behaviour at successive checkpoints", ""]
        out += _table(
            ["step", "episodes", "success", "P(encounter)", "P(wrap | encounter)", "coverage"],
            [
                [
                    str(c["step"]),
                    str(c["n_episodes"]),
                    _f(c["success"]),
                    _f(c["encounter"]),
                    _f(c["wrap_given_encounter"]),
                    _f(c["coverage"]),
                ]
                for c in cps
            ],
        )
        out.append("")
    s = an["settings"]
    out += ["Settings: " + ", ".join(f"{k} = {v}" for k, v in s.items()), ""]
    out += [f"![{f}]({f})" for f in an["figures"]] + [""]
    return out


def render_report(metrics: dict) -> str:
    """The Markdown report of merged metrics (sections `eval` and/or `analyze`)."""
    lines = ["# jaxiil evaluation and analysis", ""]
    if "eval" in metrics:
        lines += _render_eval(metrics["eval"])
    if "analyze" in metrics:
        lines += _render_analyze(metrics["analyze"])
    return "\n".join(lines).rstrip() + "\n"
