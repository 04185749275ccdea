"""The two pipelines: `evaluate_records` (maps over the workspace) and `analyze_records` (the
interaction analyses). Each computes its numbers, draws its figures into one folder, and updates
that folder's metrics.json and report.md (see `report`).

A section whose data cannot support it (no latent state recorded, too few encounters) is not an
error: its entry in metrics.json says `{"skipped": "<why>"}` and the report repeats the reason.
"""

from __future__ import annotations

import dataclasses
import os
import warnings
from collections.abc import Callable, Mapping

import numpy as np

from jaxiil.analysis import plots
from jaxiil.analysis.coverage import coverage_rate, pre_encounter_coverage_rate
from jaxiil.analysis.divergence import action_divergence
from jaxiil.analysis.encounters import (
    action_displacement,
    align,
    arm_location_name,
    encounter_locations,
    first_encounter_times,
    imu_rotation_from_encounter,
    quartiles,
)
from jaxiil.analysis.maps import OutcomeMaps, TrialMarks, outcome_maps, overall_rates, rate_map
from jaxiil.analysis.modes import ModeResult, wrapping_modes
from jaxiil.analysis.probes import probe_records
from jaxiil.analysis.records import ACTION_NAMES, EpisodeRecords
from jaxiil.analysis.report import update_outputs
from jaxiil.errors import InputError


@dataclasses.dataclass(frozen=True)
class AnalysisSettings:
    """Choices of the interaction analyses; times in seconds, converted with meta.control_hz.

    Attributes:
      align_before_s, align_after_s: span of the encounter-aligned plots.
      displacement_window_s: each side's span for the pre-to-post action displacement.
      kde_window_s: each side's span for the action KDEs and JS divergence; None for all steps.
      probe_window_s: each side's span for the latent probe; None for all steps.
      probe_test_fraction: share of episodes held out from the probe's training.
      mode_window_s: post-encounter span described for the wrapping modes.
      mode_times: instants sampled in that span.
      k_range: numbers of modes tried (inclusive); the silhouette picks one.
      n_resamples: bootstrap resamples of the JS interval.
      confidence: interval coverage.
      seed: every random choice (bootstrap, split, K-means) derives from it.
    """

    align_before_s: float = 20.0
    align_after_s: float = 40.0
    displacement_window_s: float = 5.0
    kde_window_s: float | None = None
    probe_window_s: float | None = None
    probe_test_fraction: float = 0.3
    mode_window_s: float = 30.0
    mode_times: int = 6
    k_range: tuple[int, int] = (2, 8)
    n_resamples: int = 1000
    confidence: float = 0.95
    seed: int = 0

    def steps(self, seconds: float | None, records: EpisodeRecords) -> int | None:
        """`seconds` as a whole number of control steps of `records` (at least 1; None stays)."""
        return None if seconds is None else max(1, int(round(seconds / records.dt)))


def _skip(fn, *args, **kwargs):
    """Run one analysis; an InputError (data that cannot support it) becomes a skip reason."""
    try:
        return fn(*args, **kwargs), None
    except InputError as err:
        return None, str(err)


def _save(fig, out_dir, name: str, figures: list[str]) -> None:
    """Write `fig` as out_dir/name and list it among the section's figures."""
    plots.save_figure(fig, os.path.join(out_dir, name))
    figures.append(name)


def _grid_of(records: EpisodeRecords, grid: tuple[int, int] | None) -> tuple[int, int]:
    if grid is not None:
        return int(grid[0]), int(grid[1])
    g = records.meta.get("grid")
    if isinstance(g, list | tuple) and len(g) == 2:
        return int(g[0]), int(g[1])
    raise InputError(
        f"grid: policy {records.meta['policy']!r} records have no meta.grid; give the placement "
        "grid (nx, ny) explicitly"
    )


def _condition_entry(
    records: EpisodeRecords, grid: tuple[int, int]
) -> tuple[dict, OutcomeMaps, dict]:
    maps = outcome_maps(records, grid)
    rates = overall_rates(records)
    entry = {
        "meta": records.meta,
        "n_episodes": records.n_episodes,
        "grid": list(grid),
        "rates": rates,
        "cells": {
            "success": maps.success,
            "encounter": maps.encounter,
            "wrap_given_encounter": maps.wrap_given_encounter,
            "n_trials": maps.n_trials,
            "n_encounters": maps.n_encounters,
        },
    }
    return entry, maps, rates


def _coverage_entry(records: EpisodeRecords, coverage_grid: tuple[int, int]) -> dict:
    cr = coverage_rate(records, coverage_grid)
    return {
        "n": records.n_episodes,
        "mean": float(cr.mean()),
        "sd": float(cr.std(ddof=1)) if cr.size > 1 else 0.0,
        "pre_encounter_mean": float(pre_encounter_coverage_rate(records, coverage_grid).mean()),
    }


def evaluate_records(
    records_by_condition: Mapping[str, EpisodeRecords],
    out_dir: str | os.PathLike,
    *,
    grid: tuple[int, int] | None = None,
    trial_marks: Mapping[str, TrialMarks] | None = None,
    exploration: Mapping[str, EpisodeRecords] | None = None,
    exploration_checkpoints: Mapping[str, Mapping[int, EpisodeRecords]] | None = None,
    coverage_grid: tuple[int, int] = (10, 10),
    log: Callable[[str], None] | None = None,
) -> dict:
    """Success, P(encounter) and P(wrap | encounter) over the workspace; coverage of policies.

    Args:
      records_by_condition: condition name (e.g. "IIP / cylinder r=4 cm") -> its episodes, with
        objects placed on a grid over the workspace.
      out_dir: folder for success_maps.png, exploration.png, exploration_training.png,
        report.md and metrics.json.
      grid: (nx, ny) placement cells; by default each record set's meta.grid.
      trial_marks: condition name -> real-robot trials drawn as marks on its success map.
      exploration: policy name (IIP, MLP, RNN, raster) -> episodes whose tip paths show its
        exploration and give its coverage rate (Fig. 7A).
      exploration_checkpoints: policy name -> training step -> episodes of that checkpoint,
        for the coverage rate over training (Fig. 7D).
      coverage_grid: (nx, ny) cells of the coverage rate.
      log: called with a short message as each stage starts.

    Returns:
      The `eval` section of metrics.json.
    """
    if not records_by_condition:
        raise InputError("eval: no record sets given")
    say = log or (lambda message: None)
    marks = dict(trial_marks or {})
    unknown = sorted(set(marks) - set(records_by_condition))
    if unknown:
        raise InputError(f"eval: trial marks for unknown condition(s) {', '.join(unknown)}")
    os.makedirs(out_dir, exist_ok=True)
    figures: list[str] = []
    section: dict = {
        "conditions": {},
        "marks": {
            name: {"n": int(m.success.size), "success_rate": float(m.success.mean())}
            for name, m in marks.items()
        },
        "coverage": {},
        "coverage_grid": list(coverage_grid),
        "figures": figures,
    }
    maps_by, rates_by = {}, {}
    for name, records in records_by_condition.items():
        say(f"maps of {name}")
        entry, maps_by[name], rates_by[name] = _condition_entry(records, _grid_of(records, grid))
        section["conditions"][name] = entry
    _save(plots.outcome_map_figure(maps_by, rates_by, marks), out_dir, "success_maps.png", figures)
    if exploration:
        say(f"coverage of {len(exploration)} policies")
        for name, records in exploration.items():
            section["coverage"][name] = _coverage_entry(records, coverage_grid)
        rates = {name: c["mean"] for name, c in section["coverage"].items()}
        fig = plots.exploration_figure(exploration, rates, coverage_grid)
        _save(fig, out_dir, "exploration.png", figures)
    if exploration_checkpoints:
        say("coverage over training")
        over = {
            name: [
                {
                    "step": int(step),
                    "coverage": float(coverage_rate(by_step[step], coverage_grid).mean()),
                    "n": by_step[step].n_episodes,
                }
                for step in sorted(by_step)
            ]
            for name, by_step in exploration_checkpoints.items()
        }
        section["coverage_over_training"] = over
        _save(plots.coverage_training_figure(over), out_dir, "exploration_training.png", figures)
    update_outputs(out_dir, "eval", section)
    return section


def _mode_share(
    records: EpisodeRecords, modes: ModeResult, m: int, grid: tuple[int, int]
) -> np.ndarray:
    in_mode = np.zeros(records.n_episodes, dtype=bool)
    in_mode[modes.episodes[modes.labels == m]] = True
    clustered = np.zeros(records.n_episodes, dtype=bool)
    clustered[modes.episodes] = True
    share, _ = rate_map(records.object_xy, in_mode, records.workspace, grid, where=clustered)
    return share


def _checkpoint_rows(checkpoints: Mapping[int, EpisodeRecords], coverage_grid) -> list[dict]:
    rows = []
    for step in sorted(checkpoints):
        r = checkpoints[step]
        rates = overall_rates(r)
        # show the checkpoint's typical outcome: a success where most succeed, else a failure
        # after contact (an early policy losing the object), else any episode
        ok = np.flatnonzero(r.success)
        failed = np.flatnonzero(r.encountered & ~r.success)
        if ok.size and r.success.mean() >= 0.5:
            rep = int(ok[0])
        elif failed.size:
            rep = int(failed[0])
        else:
            rep = int(ok[0]) if ok.size else 0
        rows.append(
            {
                "step": int(step),
                "n_episodes": r.n_episodes,
                "success": rates["success"]["rate"],
                "encounter": rates["encounter"]["rate"],
                "wrap_given_encounter": rates["wrap_given_encounter"]["rate"],
                "coverage": float(coverage_rate(r, coverage_grid).mean()),
                "representative": rep,
            }
        )
    return rows


def _actions_section(records: EpisodeRecords, s: AnalysisSettings, out_dir, figures) -> dict:
    """Fig. 4B, C: KDEs and JS divergence, displacement, encounter timing and place."""
    out: dict = {}
    div, why = _skip(
        action_divergence,
        records,
        window=s.steps(s.kde_window_s, records),
        n_resamples=s.n_resamples,
        confidence=s.confidence,
        seed=s.seed,
    )
    if div is None:
        out["action_divergence"] = {"skipped": why}
    else:
        out["action_divergence"] = {
            "per_dimension": dict(zip(ACTION_NAMES, div.per_dimension, strict=True)),
            "mean": div.mean,
            "ci": div.interval.as_dict() if div.interval is not None else None,
            "base": 2,
            "n_pre_steps": div.n_pre,
            "n_post_steps": div.n_post,
        }
    w_disp = s.steps(s.displacement_window_s, records)
    disp = action_displacement(records, w_disp)
    out["action_displacement"] = (
        {**quartiles(disp), "window_steps": w_disp}
        if disp.size
        else {"skipped": "no episode has steps on both sides of an encounter"}
    )
    out["encounter_time_s"] = quartiles(first_encounter_times(records))
    locs = encounter_locations(records)
    out["encounter_location"] = quartiles(locs)
    names = [arm_location_name(v) for v in locs]
    names_arr = np.array(names)
    out["encounter_regions"] = {
        r: names.count(r) for r in ("base side", "middle", "mid-tip", "tip")
    }
    if div is not None:
        enc = records.encountered
        aligned, offsets = align(
            records.actions[enc],
            records.encounter_step[enc],
            records.valid[enc],
            s.steps(s.align_before_s, records),
            s.steps(s.align_after_s, records),
        )
        fig = plots.contact_behaviour_figure(
            div,
            aligned,
            offsets,
            records.dt,
            first_encounter_times(records),
            locs,
            quartiles(disp),
        )
        _save(fig, out_dir, "contact_behaviour.png", figures)
    if records.encountered.any():
        # the proprioceptive response: how far each IMU turned within the window after contact
        w = s.steps(s.displacement_window_s, records)
        angles, offsets = imu_rotation_from_encounter(
            records, s.steps(s.align_before_s, records), s.steps(s.align_after_s, records)
        )
        at = min(int(np.searchsorted(offsets, w - 1)), offsets.size - 1)
        out["imu_rotation_after_window_deg"] = {
            region: np.nanmedian(angles[names_arr == region, at], axis=0)
            for region in out["encounter_regions"]
            if np.any(names_arr == region) and np.any(np.isfinite(angles[names_arr == region, at]))
        }
        fig = plots.imu_response_figure(angles, offsets, records.dt, locs)
        _save(fig, out_dir, "imu_response.png", figures)
    return out


def _probe_section(records: EpisodeRecords, s: AnalysisSettings, out_dir, figures) -> dict:
    """Fig. 7B: the pre/post latent probe and its encounter-aligned projection."""
    probe, why = _skip(
        probe_records,
        records,
        window=s.steps(s.probe_window_s, records),
        test_fraction=s.probe_test_fraction,
        seed=s.seed,
    )
    if probe is None:
        return {"skipped": why}
    test = probe.test_groups
    proj, offsets = align(
        probe.project(records.latents[test]),
        records.encounter_step[test],
        records.valid[test],
        s.steps(s.align_before_s, records),
        s.steps(s.align_after_s, records),
    )
    _save(
        plots.latent_probe_figure(proj, offsets, records.dt, probe.summary()),
        out_dir,
        "latent_probe.png",
        figures,
    )
    return probe.summary()


def _modes_section(
    records: EpisodeRecords, s: AnalysisSettings, grid: tuple[int, int], out_dir, figures
) -> dict:
    """Fig. 5A-C: grasp progress, contact force along the arm, and the wrapping modes."""
    w_mode = s.steps(s.mode_window_s, records)
    modes, why = _skip(
        wrapping_modes,
        records,
        window=w_mode,
        n_times=s.mode_times,
        k_range=s.k_range,
        seed=s.seed,
    )
    if modes is None:
        return {"skipped": why}
    ee = np.flatnonzero(records.encountered)
    args = (records.encounter_step[ee], records.valid[ee], 0, w_mode)
    progress, offsets = align(np.abs(records.wrap_angle[ee]) / (2 * np.pi), *args)
    force, _ = align(records.contact_force[ee], *args)
    with warnings.catch_warnings():
        # a late offset that no episode reached is NaN for all; the map shows it blank
        warnings.simplefilter("ignore", RuntimeWarning)
        force_mean = np.nanmean(force, axis=0)
    fig = plots.wrapping_modes_figure(records, modes, progress, force_mean, offsets, grid, w_mode)
    _save(fig, out_dir, "wrapping_modes.png", figures)
    return {
        "k": modes.k,
        "criterion": "maximum silhouette score",
        "silhouette": {str(k): v for k, v in modes.silhouette.items()},
        "window_steps": w_mode,
        "n_times": s.mode_times,
        "modes": [
            {
                "mode": m + 1,
                "count": int(modes.count[m]),
                "success_rate": float(modes.success_rate[m]),
                "direction": modes.direction[m],
                "encounter_location": float(modes.encounter_location[m]),
                "representative_episode": int(modes.representative[m]),
                "object_xy_mean": records.object_xy[modes.episodes[modes.labels == m]].mean(0),
                # share of each placement cell's clustered episodes that fall in this mode
                "cell_share": _mode_share(records, modes, m, grid),
            }
            for m in range(modes.k)
        ],
    }


def analyze_records(
    records: EpisodeRecords,
    out_dir: str | os.PathLike,
    *,
    settings: AnalysisSettings | None = None,
    checkpoints: Mapping[int, EpisodeRecords] | None = None,
    coverage_grid: tuple[int, int] = (10, 10),
    placement_grid: tuple[int, int] | None = None,
    log: Callable[[str], None] | None = None,
) -> dict:
    """The interaction analyses of one policy's episodes (paper Figs. 4, 5 and 7B).

    Args:
      records: the episodes (one policy and object).
      out_dir: folder for contact_behaviour.png, latent_probe.png, wrapping_modes.png,
        checkpoints.png, report.md and metrics.json.
      settings: analysis choices; defaults if None.
      checkpoints: training step -> episodes of that checkpoint, for the behaviour over
        training.
      coverage_grid: (nx, ny) cells of the coverage rate.
      placement_grid: (nx, ny) cells drawn under the mode map; meta.grid, else 8 x 8.
      log: called with a short message as each stage starts (the command prints them).

    Returns:
      The `analyze` section of metrics.json.
    """
    s = settings or AnalysisSettings()
    say = log or (lambda message: None)
    os.makedirs(out_dir, exist_ok=True)
    try:
        grid = _grid_of(records, placement_grid)
    except InputError:
        grid = (8, 8)
    figures: list[str] = []
    section: dict = {
        "meta": records.meta,
        "n_episodes": records.n_episodes,
        "n_encountered": int(records.encountered.sum()),
        "rates": overall_rates(records),
        "settings": dataclasses.asdict(s),
        "figures": figures,
    }
    say(f"actions around the encounter ({s.n_resamples} bootstrap resamples)")
    section.update(_actions_section(records, s, out_dir, figures))
    say("latent probe")
    section["latent_probe"] = _probe_section(records, s, out_dir, figures)
    say("wrapping modes")
    section["modes"] = _modes_section(records, s, grid, out_dir, figures)
    if checkpoints:
        say(f"{len(checkpoints)} checkpoints")
        rows = _checkpoint_rows(checkpoints, coverage_grid)
        section["checkpoints"] = rows
        fig = plots.checkpoints_figure(
            checkpoints, {r["step"]: r for r in rows}, s.steps(s.mode_window_s, records)
        )
        _save(fig, out_dir, "checkpoints.png", figures)
    update_outputs(out_dir, "analyze", section)
    return section
