"""Figures laid out like the paper's, drawn with matplotlib's Agg backend.

Every function takes already computed results, returns a `matplotlib.figure.Figure` and draws
nothing on screen; `save_figure` writes it atomically. matplotlib is imported inside the
functions so that importing the analysis package stays cheap.
"""

from __future__ import annotations

import os
from collections.abc import Mapping

import numpy as np

from jaxiil.analysis.records import ACTION_NAMES, EpisodeRecords
from jaxiil.atomic import atomic_path

PRE_COLOUR = "#4C72B0"
POST_COLOUR = "#DD8452"
OK_COLOUR = "#2CA02C"
FAIL_COLOUR = "#D62728"
DEFAULT_OBJECT_RADIUS = 0.04


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plt.rcParams.update({"font.size": 8, "axes.titlesize": 9, "axes.labelsize": 8})
    return plt


def save_figure(fig, path: str | os.PathLike, dpi: int = 150) -> None:
    """Write `fig` as a PNG to `path` atomically and close it."""
    plt = _plt()
    try:
        with atomic_path(path, ".png") as tmp:
            fig.savefig(tmp, format="png", dpi=dpi, bbox_inches="tight")
    finally:
        plt.close(fig)


def _mode_colours(k: int):
    plt = _plt()
    cmap = plt.get_cmap("tab10")
    return [cmap(i % 10) for i in range(k)]


def _workspace_axes(ax, workspace, grid=None):
    x0, x1, y0, y1 = workspace
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    if grid is not None:
        for x in np.linspace(x0, x1, grid[0] + 1):
            ax.axvline(x, color="0.85", lw=0.4, zorder=0)
        for y in np.linspace(y0, y1, grid[1] + 1):
            ax.axhline(y, color="0.85", lw=0.4, zorder=0)


def _object_radius(records: EpisodeRecords) -> float:
    r = records.meta.get("object_radius")
    return float(r) if isinstance(r, int | float) and r > 0 else DEFAULT_OBJECT_RADIUS


def draw_episode_topdown(
    ax, records: EpisodeRecords, e: int, n_shapes: int = 5, after: int | None = None
):
    """Top view of episode `e`: base path, tip path, arm shapes after the encounter, object.

    Args:
      ax: matplotlib axes.
      records: the episodes.
      e: episode index.
      n_shapes: arm shapes drawn, from the encounter to the end (or to `after` steps past it).
      after: steps past the encounter to draw shapes over; None to the end.
    """
    plt = _plt()
    length = int(records.lengths[e])
    enc = int(records.encounter_step[e])
    ax.plot(*records.base_xy[e, :length].T, color="0.6", lw=0.8, label="base")
    end_pre = enc if enc >= 0 else length
    ax.plot(*records.tip_xy[e, :end_pre].T, color=PRE_COLOUR, lw=0.8, label="tip (explore)")
    radius = _object_radius(records)
    ax.add_patch(plt.Circle(records.object_xy[e], radius, color="0.75", zorder=1))
    if enc >= 0:
        last = length - 1 if after is None else min(length - 1, enc + after)
        steps = np.unique(np.round(np.linspace(enc, last, n_shapes)).astype(int))
        cmap = plt.get_cmap("viridis")
        for i, k in enumerate(steps):
            shape = records.positions[e, k]
            ax.plot(shape[:, 0], shape[:, 1], color=cmap(i / max(len(steps) - 1, 1)), lw=1.4)
        ax.plot(*records.tip_xy[e, enc], marker="*", color=POST_COLOUR, ms=7, label="encounter")
    ax.set_aspect("equal")


def _zoom(ax, records: EpisodeRecords, e: int, margin: float = 0.12):
    cx, cy = records.object_xy[e]
    ax.set_xlim(cx - margin, cx + margin)
    ax.set_ylim(cy - margin, cy + margin)
    ax.set_xticks([])
    ax.set_yticks([])


def outcome_map_figure(
    maps_by_condition: Mapping, rates_by_condition: Mapping, marks_by_condition: Mapping
):
    """Fig. 2B, C: per condition, success rate with trial marks, P(encounter), P(wrap | encounter).

    Args:
      maps_by_condition: name -> `OutcomeMaps`.
      rates_by_condition: name -> `overall_rates` dict.
      marks_by_condition: name -> `TrialMarks` (conditions without marks are simply absent).
    """
    plt = _plt()
    names = list(maps_by_condition)
    fig, axes = plt.subplots(len(names), 3, figsize=(10, 3.2 * len(names)), squeeze=False)
    panels = (
        ("success", "success rate", "success"),
        ("encounter", "P(encounter)", "encounter"),
        ("wrap_given_encounter", "P(wrap | encounter)", "wrap_given_encounter"),
    )
    for row, name in enumerate(names):
        maps = maps_by_condition[name]
        for col, (field, label, rate_key) in enumerate(panels):
            ax = axes[row, col]
            x0, x1, y0, y1 = maps.workspace
            im = ax.imshow(
                getattr(maps, field),
                origin="lower",
                extent=(x0, x1, y0, y1),
                vmin=0,
                vmax=1,
                cmap="cividis",
                interpolation="nearest",  # no green: the marks stay visible
            )
            _workspace_axes(ax, maps.workspace)
            rate = rates_by_condition[name][rate_key]["rate"]
            ax.set_title(f"{name}\n{label} = {rate:.3f}" if col == 0 else f"{label} = {rate:.3f}")
            fig.colorbar(im, ax=ax, fraction=0.046, pad=0.03)
            if col == 0 and name in marks_by_condition:
                marks = marks_by_condition[name]
                ok = marks.success
                ax.scatter(
                    *marks.object_xy[ok].T,
                    s=45,
                    facecolors="none",
                    edgecolors=OK_COLOUR,
                    linewidths=1.8,
                    label=f"real success ({ok.sum()})",
                )
                ax.scatter(
                    *marks.object_xy[~ok].T,
                    s=45,
                    marker="x",
                    color=FAIL_COLOUR,
                    linewidths=1.8,
                    label=f"real failure ({(~ok).sum()})",
                )
                ax.legend(
                    loc="upper center",
                    bbox_to_anchor=(0.5, -0.18),
                    ncol=2,
                    fontsize=6,
                    frameon=False,
                )
    fig.tight_layout()
    return fig


def exploration_figure(
    records_by_policy: Mapping, rate_by_policy: Mapping, grid, n_episodes: int = 3
):
    """Fig. 7A: top-down exploration trajectories of several policies with their coverage rate.

    Args:
      records_by_policy: name -> `EpisodeRecords`.
      rate_by_policy: name -> mean coverage rate.
      grid: (nx, ny) coverage cells drawn as light lines.
      n_episodes: episodes drawn per policy (the first ones).
    """
    plt = _plt()
    names = list(records_by_policy)
    fig, axes = plt.subplots(1, len(names), figsize=(3.0 * len(names), 3.2), squeeze=False)
    for ax, name in zip(axes[0], names, strict=True):
        records = records_by_policy[name]
        _workspace_axes(ax, records.workspace, grid)
        cmap = plt.get_cmap("viridis")
        for i in range(min(n_episodes, records.n_episodes)):
            length = int(records.lengths[i])
            xy = records.tip_xy[i, :length]
            ax.plot(*xy.T, lw=0.8, color=cmap(i / max(n_episodes - 1, 1)), alpha=0.9)
        ax.set_title(f"{name}\ncr = {rate_by_policy[name]:.2f}")
    fig.tight_layout()
    return fig


def coverage_training_figure(over: Mapping):
    """Fig. 7D: workspace coverage rate at successive checkpoints, one line per policy.

    Args:
      over: policy name -> list of {"step", "coverage"} dicts in step order.
    """
    plt = _plt()
    fig, ax = plt.subplots(figsize=(5.5, 3.2))
    for name, rows in over.items():
        ax.plot([r["step"] for r in rows], [r["coverage"] for r in rows], marker="o", label=name)
    ax.set_xlabel("training step")
    ax.set_ylabel("coverage rate")
    ax.set_ylim(0, 1.02)
    ax.set_title("workspace exploration over training")
    ax.legend(fontsize=7)
    fig.tight_layout()
    return fig


def contact_behaviour_figure(div, aligned_actions, offsets, dt, times_s, locations, displacement):
    """Fig. 4B, C: action KDEs before/after the encounter, encounter-aligned actions, and the
    distributions of first-encounter time and arm location.

    Args:
      div: `ActionDivergence`.
      aligned_actions: (E_enc, W, 4) actions aligned to the encounter (NaN outside episodes).
      offsets: (W,) step offsets.
      dt: seconds per step.
      times_s: (E_enc,) first-encounter times.
      locations: (E_enc,) arc-length fractions.
      displacement: `quartiles` dict of the pre-to-post displacement.
    """
    plt = _plt()
    fig = plt.figure(figsize=(11, 7.8))
    gs = fig.add_gridspec(3, 4, hspace=0.6, wspace=0.3)
    for d in range(4):
        ax = fig.add_subplot(gs[0, d])
        ax.fill_between(div.grid[d], div.density_pre[d], color=PRE_COLOUR, alpha=0.4, label="pre")
        ax.fill_between(
            div.grid[d], div.density_post[d], color=POST_COLOUR, alpha=0.4, label="post"
        )
        ax.set_xlim(-1.1, 1.1)
        tag = "B1 " if d == 0 else ""
        ax.set_title(f"{tag}{ACTION_NAMES[d]}  JS = {div.per_dimension[d]:.3f}")
        ax.set_xlabel("action")
        if d == 0:
            ax.set_ylabel("density")
            ax.legend(fontsize=7)
    t = offsets * dt
    for d in range(4):
        ax = fig.add_subplot(gs[1, d])
        vals = aligned_actions[:, :, d]
        for row in vals[: min(10, len(vals))]:
            ax.plot(t, row, color="0.75", lw=0.4, alpha=0.7)
        # only offsets that some episode reached: an all-NaN column has no percentile
        have = np.sum(np.isfinite(vals), axis=0) > 0
        q25, med, q75 = np.nanpercentile(vals[:, have], [25, 50, 75], axis=0)
        ax.fill_between(t[have], q25, q75, color=PRE_COLOUR, alpha=0.35, lw=0, label="IQR")
        ax.plot(t[have], med, color="k", lw=1.2)
        ax.axvline(0, color=FAIL_COLOUR, lw=0.8, ls="--")
        ax.set_ylim(-1.05, 1.05)
        ax.set_xlabel("time from encounter (s)")
        ax.set_title(("B2 " if d == 0 else "") + ACTION_NAMES[d])
    iv = div.interval
    ci = f" ({iv.confidence:.0%} CI {iv.low:.3f}–{iv.high:.3f})" if iv is not None else ""
    fig.suptitle(
        f"mean JS = {div.mean:.3f}{ci};  median pre-to-post displacement = "
        f"{displacement['median']:.2f} (IQR {displacement['q25']:.2f}–{displacement['q75']:.2f})",
        fontsize=9,
        y=0.96,
    )
    ax = fig.add_subplot(gs[2, 0:2])
    ax.hist(times_s, bins=20, color=PRE_COLOUR, alpha=0.8)
    ax.set_xlabel("first-encounter time (s)")
    ax.set_ylabel("episodes")
    ax.set_title("C1 when the first encounter happens")
    ax = fig.add_subplot(gs[2, 2:4])
    ax.hist(locations, bins=np.linspace(0, 1, 21), color=POST_COLOUR, alpha=0.8)
    ax.set_xlabel("arc-length fraction of first contact (0 base, 1 tip)")
    ax.set_title("C2 where along the arm")
    return fig


def imu_response_figure(angles, offsets, dt, locations):
    """Fig. 4A(b): IMU response to the encounter, grouped by where along the arm it happened.

    Args:
      angles: (E_enc, W, 4) rotation of each IMU from its pre-encounter orientation, degrees.
      offsets: (W,) step offsets.
      dt: seconds per step.
      locations: (E_enc,) arc-length fractions of the first contact.
    """
    from jaxiil.analysis.encounters import arm_location_name

    plt = _plt()
    names = np.array([arm_location_name(v) for v in locations])
    groups = [g for g in ("base side", "middle", "mid-tip", "tip") if np.any(names == g)]
    colours = dict(zip(groups, _mode_colours(len(groups)), strict=True))
    fig, axes = plt.subplots(1, 4, figsize=(11, 3.0), sharey=True)
    t = offsets * dt
    for i, ax in enumerate(axes):
        for g in groups:
            vals = angles[names == g, :, i]
            have = np.sum(np.isfinite(vals), axis=0) > 0
            q25, med, q75 = np.nanpercentile(vals[:, have], [25, 50, 75], axis=0)
            ax.fill_between(t[have], q25, q75, color=colours[g], alpha=0.2, lw=0)
            ax.plot(t[have], med, color=colours[g], lw=1.3, label=f"{g} (n = {len(vals)})")
        ax.axvline(0, color=FAIL_COLOUR, lw=0.8, ls="--")
        ax.set_title(
            ("A " if i == 0 else "")
            + f"IMU {i + 1}"
            + (" (base)" if i == 0 else " (tip)" if i == 3 else "")
        )
        ax.set_xlabel("time from encounter (s)")
    axes[0].set_ylabel("rotation from pre-encounter pose (deg)")
    axes[-1].legend(fontsize=6, title="first contact at", title_fontsize=6)
    fig.tight_layout()
    return fig


def latent_probe_figure(projection, offsets, dt, summary):
    """Fig. 7B: latent states projected on the probe's discriminative direction, aligned.

    Args:
      projection: (E_test, W) signed distance to the probe's boundary, held-out episodes.
      offsets: (W,) step offsets.
      dt: seconds per step.
      summary: `ProbeResult.summary()`.
    """
    plt = _plt()
    fig, ax = plt.subplots(figsize=(5.5, 3.4))
    t = offsets * dt
    for row in projection[: min(40, len(projection))]:
        ax.plot(t, row, color="0.75", lw=0.4)
    have = np.sum(np.isfinite(projection), axis=0) > 0
    med = np.nanmedian(projection[:, have], axis=0)
    ax.plot(t[have], med, color="k", lw=1.5, label="median")
    ax.axvline(0, color=FAIL_COLOUR, lw=0.8, ls="--", label="encounter")
    ax.axhline(0, color="0.4", lw=0.6, ls=":", label="decision boundary")
    ax.set_xlabel("time from encounter (s)")
    ax.set_ylabel("projection on discriminative direction")
    ax.set_title(
        f"latent probe (held-out episodes): accuracy {summary['accuracy']:.3f}, "
        f"AUC {summary['auc']:.3f}"
    )
    ax.legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    return fig


def wrapping_modes_figure(
    records: EpisodeRecords, modes, progress, force_mean, offsets, grid, window: int
):
    """Fig. 5: grasp progress and contact-force evolution after the encounter, mode map, mode
    selection curve and a representative episode per mode.

    Args:
      records: the episodes.
      modes: `ModeResult`.
      progress: (E_enc, W) |wrap angle| / 2π aligned to the encounter (offsets ≥ 0).
      force_mean: (W, n_elem) mean contact force along the arm after the encounter.
      offsets: (W,) step offsets (from 0).
      grid: (nx, ny) placement cells, drawn as light lines.
      window: steps past the encounter over which representative shapes are drawn.
    """
    plt = _plt()
    k = modes.k
    colours = _mode_colours(k)
    n_cols = max(4, min(k, 6))
    n_rows_c = int(np.ceil(k / n_cols))
    fig = plt.figure(figsize=(2.8 * n_cols, 3.0 * (1 + n_rows_c)))
    gs = fig.add_gridspec(1 + n_rows_c, n_cols, hspace=0.55, wspace=0.55)
    t = offsets * records.dt
    label_of = np.full(records.n_episodes, -1)
    label_of[modes.episodes] = modes.labels
    enc_eps = np.flatnonzero(records.encountered)

    ax = fig.add_subplot(gs[0, 0])
    for row, e in zip(progress, enc_eps, strict=True):
        m = label_of[e]
        ax.plot(t, row, color=colours[m] if m >= 0 else "0.7", lw=0.5, alpha=0.7)
    ax.set_xlabel("time from encounter (s)")
    ax.set_ylabel("grasp progress |wrap angle| / 2π")
    ax.set_title("A1 grasp progress")

    ax = fig.add_subplot(gs[0, 1])
    im = ax.imshow(
        force_mean.T,
        origin="lower",
        aspect="auto",
        cmap="magma",
        extent=(t[0], t[-1] + records.dt, 0, 1),
    )
    ax.set_xlabel("time from encounter (s)")
    ax.set_ylabel("arc length (0 base, 1 tip)")
    ax.set_title("A2 mean contact force (N) along the arm")
    fig.colorbar(im, ax=ax, fraction=0.046, pad=0.03)

    ax = fig.add_subplot(gs[0, 2])
    _workspace_axes(ax, records.workspace, grid)
    rng = np.random.default_rng(0)
    cell = np.array(
        [records.workspace[1] - records.workspace[0], records.workspace[3] - records.workspace[2]]
    )
    cell = cell / np.array(grid)
    for m in range(k):
        ep = modes.episodes[modes.labels == m]
        # placements repeat per cell: a small jitter keeps coincident dots visible
        xy = records.object_xy[ep] + rng.uniform(-0.3, 0.3, (ep.size, 2)) * cell
        ax.scatter(*xy.T, s=10, color=colours[m], label=f"mode {m + 1}")
    ax.set_title(f"B {k} modes over the workspace")
    ax.legend(
        fontsize=6,
        loc="upper center",
        bbox_to_anchor=(0.5, -0.2),
        ncol=4,
        frameon=False,
        handletextpad=0.1,
        columnspacing=0.6,
    )

    ax = fig.add_subplot(gs[0, 3])
    ks = sorted(modes.silhouette)
    ax.plot(ks, [modes.silhouette[j] for j in ks], marker="o", color="k")
    ax.axvline(k, color=FAIL_COLOUR, ls="--", lw=0.8)
    ax.set_xlabel("number of modes k")
    ax.set_ylabel("silhouette score")
    ax.set_title("mode count: max silhouette")

    for m in range(k):
        ax = fig.add_subplot(gs[1 + m // n_cols, m % n_cols])
        e = int(modes.representative[m])
        draw_episode_topdown(ax, records, e, n_shapes=5, after=window)
        _zoom(ax, records, e)
        for side in ax.spines.values():
            side.set_color(colours[m])
            side.set_linewidth(2)
        ax.set_title(
            f"C mode {m + 1} ({modes.direction[m]}), sr = {modes.success_rate[m]:.2f}, "
            f"n = {modes.count[m]}",
            fontsize=7,
        )
    return fig


def checkpoints_figure(records_by_step: Mapping, metrics_by_step: Mapping, window: int):
    """Fig. 5D: behaviour at successive training checkpoints.

    Args:
      records_by_step: checkpoint step -> `EpisodeRecords`.
      metrics_by_step: step -> dict with "success", "encounter", "wrap_given_encounter" (rates)
        and "coverage" (mean coverage rate) and "representative" (episode index).
      window: steps past the encounter drawn for the representative episodes.
    """
    plt = _plt()
    steps = sorted(records_by_step)
    n = len(steps)
    fig = plt.figure(figsize=(max(8, 2.6 * n), 6))
    gs = fig.add_gridspec(2, n, hspace=0.45)
    ax = fig.add_subplot(gs[0, :])
    for key, colour in (
        ("success", OK_COLOUR),
        ("encounter", PRE_COLOUR),
        ("wrap_given_encounter", POST_COLOUR),
        ("coverage", "0.4"),
    ):
        ax.plot(
            steps, [metrics_by_step[s][key] for s in steps], marker="o", color=colour, label=key
        )
    ax.set_xlabel("training step")
    ax.set_ylim(-0.05, 1.05)
    ax.legend(fontsize=7, ncol=4)
    ax.set_title("D behaviour over training")
    for i, s in enumerate(steps):
        ax = fig.add_subplot(gs[1, i])
        records = records_by_step[s]
        e = int(metrics_by_step[s]["representative"])
        draw_episode_topdown(ax, records, e, n_shapes=5, after=window)
        _zoom(ax, records, e, margin=0.15)
        ok = "success" if records.success[e] else "failure"
        ax.set_title(f"step {s}: {ok}", fontsize=7)
    return fig
