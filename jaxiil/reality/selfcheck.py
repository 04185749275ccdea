"""`jaxiil gap selfcheck`: the diagnosis scored on reality-model logs whose effects it is not told.

Draws single effects (each effect in turn, in a shuffled order) and pairs at random magnitudes a
real arm would plausibly show (30 % to 100 % of each effect's plausible range, either sign for
the signed ones), simulates logs with the reality model, runs the diagnosis on the logs alone
(the truth stays here: the logs' meta is stripped of it before the diagnosis reads them) and
scores: the top-1 rate and the confusion matrix over the single draws, fitted against true
values, and the held-out gap left after adding the top-ranked and the true effect. Floors (the
issue's): the true single effect ranked first in >= 90 % of the draws, and after adding it the
held-out gap <= 25 % of the nominal.

Every draw uses the same trial design (actions, placements): the candidates' sweeps do not
depend on the truth, so their replays are simulated once and reused across draws.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from jaxiil.atomic import atomic_open
from jaxiil.errors import InputError
from jaxiil.reality import diagnose, replay, simulate
from jaxiil.reality import trials as trial_setup
from jaxiil.reality.effects import NAMES, SPECS, EffectSet
from jaxiil.triallog import read_trial, write_trial

TOP1_FLOOR = 0.9
REMAINING_FLOOR = 0.25


def draw_magnitude(rng: np.random.Generator, name: str) -> float:
    """A plausible, clearly non-zero magnitude: 30-100 % of the plausible bound (sign random)."""
    lo, hi = SPECS[name].plausible
    bound = hi if lo >= 0 or rng.random() < 0.5 else lo
    return float(np.round(bound * rng.uniform(0.3, 1.0), 3))


def _blind_copy(src: Path, dst: Path) -> None:
    """Copy trial logs with the truth (meta.effects) removed."""
    dst.mkdir(parents=True, exist_ok=True)
    for p in sorted(src.glob("*.npz")):
        t = read_trial(p)
        meta = {k: v for k, v in t.pop("meta").items() if k != "effects"}
        write_trial(dst / p.name, meta=meta, **t)


def run_selfcheck(
    out,
    draws: int = 11,
    pairs: int = 3,
    n_trials: int = 6,
    seed: int = 0,
    grad_steps: int = 0,
    progress=None,
) -> dict:
    """Run the self-check and write selfcheck.json / selfcheck.md into `out`.

    Returns:
      the JSON content (with `summary`, a sentence, and `floors_met`).
    """
    if draws < 0 or pairs < 0 or draws + pairs < 1:
        raise InputError("--draws/--pairs: need at least one draw")
    if n_trials < 2:
        raise InputError(f"--trials: need at least 2 per draw, got {n_trials}")
    progress = progress or (lambda msg: None)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.time()
    cfg = trial_setup.trial_config()
    design = trial_setup.design(n_trials, seed, cfg)
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x5C]))
    order = list(rng.permutation(len(NAMES)))
    plan = []
    for d in range(draws):
        name = NAMES[order[d % len(NAMES)]]
        plan.append({name: draw_magnitude(rng, name)})
    for _ in range(pairs):
        a, b = rng.choice(len(NAMES), 2, replace=False)
        plan.append(
            {NAMES[a]: draw_magnitude(rng, NAMES[a]), NAMES[b]: draw_magnitude(rng, NAMES[b])}
        )
    sim = None
    records = []
    for d, truth in enumerate(plan):
        eff = EffectSet(truth, seed=int(seed) * 1000 + d + 1)
        progress(f"draw {d + 1}/{len(plan)}: {eff.describe()}")
        folder = out / f"draw_{d:02d}"
        logs, blind = folder / "logs", folder / "blind"
        if not any(logs.glob("*.npz")):
            simulate.write_logs(logs, eff, n_trials, seed, cfg, design=design)
        if not any(blind.glob("*.npz")):
            _blind_copy(logs, blind)
        trials = replay.load_trials(blind)
        if sim is None:
            sim = replay.Simulator(trials)
        else:
            sim.trials.obs = trials.obs  # same design: only the logged orientations differ
        t_draw = time.time()
        rep, _ = diagnose.diagnose(trials, sim=sim, grad_steps=grad_steps, progress=progress)
        with atomic_open(folder / "report.json", "w") as f:
            json.dump(rep, f, indent=1)
        ranking = rep["ranking"]
        by_name = {r["effect"]: r for r in ranking}
        nominal = rep["gap_nominal_deg"]
        rec = {
            "draw": d,
            "truth": truth,
            "kind": "single" if len(truth) == 1 else "pair",
            "gap_nominal_deg": nominal,
            "top": ranking[0]["effect"],
            "top_fitted": ranking[0]["fitted"],
            "remaining_after_top": ranking[0]["gap_after_deg"] / nominal if nominal > 0 else 0.0,
            "selected": [e["effect"] for e in rep["selected"]["effects"]],
            "selected_gap_fraction": rep["selected"]["gap_deg"] / nominal if nominal > 0 else 0.0,
            "fitted": {n: by_name[n]["fitted"] for n in truth},
            "fitted_std": {n: by_name[n]["fitted_std"] for n in truth},
            "remaining_after_true": {
                n: by_name[n]["gap_after_deg"] / nominal if nominal > 0 else 0.0 for n in truth
            },
            "seconds": time.time() - t_draw,
        }
        records.append(rec)
        progress(
            f"  truth {eff.describe()} -> top {rec['top']} ({rec['top_fitted']:.3g}), "
            f"gap {nominal:.2f} deg -> {100 * rec['remaining_after_top']:.0f} %"
        )
    result = summarise(records)
    result.update(
        {
            "design": {
                "trials_per_draw": n_trials,
                "seed": seed,
                "config": "trials.DEFAULT_CONFIG",
            },
            "grad_steps": grad_steps,
            "simulated_trials": sim.runs if sim else 0,
            "seconds": time.time() - t0,
            "draws": records,
        }
    )
    with atomic_open(out / "selfcheck.json", "w") as f:
        json.dump(result, f, indent=1)
    with atomic_open(out / "selfcheck.md", "w") as f:
        f.write(markdown(result))
    return result


def summarise(records: list[dict]) -> dict:
    """Top-1 rate, confusion matrix, fitted vs true, remaining gaps; the floors."""
    singles = [r for r in records if r["kind"] == "single"]
    pairs = [r for r in records if r["kind"] == "pair"]
    names = sorted({n for r in singles for n in r["truth"]} | {r["top"] for r in singles})
    confusion = {t: {p: 0 for p in names} for t in names}
    for r in singles:
        (true,) = r["truth"]
        confusion[true][r["top"]] += 1
    hits = [next(iter(r["truth"])) == r["top"] for r in singles]
    remaining_true = [next(iter(r["remaining_after_true"].values())) for r in singles]
    remaining_top = [r["remaining_after_top"] for r in singles]
    top1 = float(np.mean(hits)) if singles else None
    worst = float(np.max(remaining_true)) if singles else None
    confused = sorted(
        {(next(iter(r["truth"])), r["top"]) for r in singles if next(iter(r["truth"])) != r["top"]}
    )
    floors = singles != [] and top1 >= TOP1_FLOOR and worst <= REMAINING_FLOOR
    pair_hits = [r["top"] in r["truth"] for r in pairs]
    pair_both = [set(r["truth"]) <= set(r["selected"]) for r in pairs]
    summary = (
        f"single effects: true effect ranked first in {sum(hits)}/{len(singles)} draws "
        f"(floor {TOP1_FLOOR:.0%}); held-out gap after adding it: mean "
        f"{100 * np.mean(remaining_true):.0f} %, worst {100 * worst:.0f} % of nominal (floor "
        f"{REMAINING_FLOOR:.0%}); pairs: top effect one of the two in {sum(pair_hits)}/"
        f"{len(pairs)}, both selected in {sum(pair_both)}/{len(pairs)}"
        if singles
        else "no single-effect draw"
    )
    return {
        "summary": summary,
        "floors_met": bool(floors),
        "top1_rate": top1,
        "confusion": confusion,
        "confused_pairs": [list(c) for c in confused],
        "remaining_after_true_mean": float(np.mean(remaining_true)) if singles else None,
        "remaining_after_true_worst": worst,
        "remaining_after_top_mean": float(np.mean(remaining_top)) if singles else None,
        "pairs_top_in_truth": int(sum(pair_hits)),
        "pairs_both_selected": int(sum(pair_both)),
        "n_pairs": len(pairs),
    }


def markdown(res: dict) -> str:
    lines = ["# Diagnosis self-check", "", res["summary"] + ".", ""]
    lines += [f"Floors met: **{res['floors_met']}**; {res['seconds']:.0f} s in all.", ""]
    conf = res["confusion"]
    names = list(conf)
    lines += ["## Confusion matrix (single effects: rows true, columns ranked first)", ""]
    lines += ["| true \\ top | " + " | ".join(names) + " |"]
    lines += ["| --- " * (len(names) + 1) + "|"]
    for t in names:
        lines.append(f"| {t} | " + " | ".join(str(conf[t][p]) for p in names) + " |")
    lines += [
        "",
        "## Draws",
        "",
        "| draw | truth | nominal gap (deg) | top | fitted | left (true) | selected |",
    ]
    lines += ["| --- | --- | --- | --- | --- | --- | --- |"]
    for r in res["draws"]:
        truth = ", ".join(f"{k}={v:g}" for k, v in r["truth"].items())
        fitted = ", ".join(f"{k}={v:.3g}" for k, v in r["fitted"].items())
        left = ", ".join(f"{100 * v:.0f} %" for v in r["remaining_after_true"].values())
        lines.append(
            f"| {r['draw']} | {truth} | {r['gap_nominal_deg']:.2f} | {r['top']} | {fitted} | "
            f"{left} | {', '.join(r['selected']) or 'none'} |"
        )
    lines.append("")
    return "\n".join(lines)
