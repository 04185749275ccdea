"""Outcome rates per workspace cell: success, P(encounter) and P(wrap | encounter).

Objects are placed on a grid over the reachable workspace with several episodes per cell
(Fig. 2B, C). A cell's rate is the fraction of its episodes with the outcome; cells without
episodes are NaN (drawn blank). Overall rates come with Wilson score intervals
(`scipy.stats.binomtest`).
"""

from __future__ import annotations

import dataclasses
import os

import numpy as np
import scipy.stats

from jaxiil.analysis.coverage import cell_index
from jaxiil.analysis.records import EpisodeRecords
from jaxiil.errors import InputError


def rate_map(
    object_xy: np.ndarray,
    outcome: np.ndarray,
    workspace: tuple[float, float, float, float],
    grid: tuple[int, int],
    where: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Fraction of episodes with `outcome` in each cell of the object placement.

    Args:
      object_xy: (E, 2) object positions.
      outcome: (E,) bool.
      workspace: (x_min, x_max, y_min, y_max).
      grid: (nx, ny).
      where: (E,) bool, the episodes that count (e.g. those with an encounter, for a
        conditional rate); all if None.

    Returns:
      rate: (ny, nx) float, NaN in cells with no counted episode; row 0 is y_min.
      count: (ny, nx) int, counted episodes per cell.
    """
    nx, ny = int(grid[0]), int(grid[1])
    cells = cell_index(object_xy, workspace, grid)
    use = cells >= 0
    if where is not None:
        use &= np.asarray(where, dtype=bool)
    count = np.bincount(cells[use], minlength=nx * ny)
    hits = np.bincount(
        cells[use], weights=np.asarray(outcome, dtype=np.float64)[use], minlength=nx * ny
    )
    with np.errstate(invalid="ignore", divide="ignore"):
        rate = np.where(count > 0, hits / np.maximum(count, 1), np.nan)
    return rate.reshape(ny, nx), count.reshape(ny, nx)


@dataclasses.dataclass(frozen=True)
class OutcomeMaps:
    """Per-cell rates of one record set; each map is (ny, nx) with row 0 at y_min.

    Attributes:
      success, encounter, wrap_given_encounter: rate maps.
      n_trials: episodes per cell; n_encounters: encountered episodes per cell.
      workspace, grid: the cell layout.
    """

    success: np.ndarray
    encounter: np.ndarray
    wrap_given_encounter: np.ndarray
    n_trials: np.ndarray
    n_encounters: np.ndarray
    workspace: tuple[float, float, float, float]
    grid: tuple[int, int]


def outcome_maps(records: EpisodeRecords, grid: tuple[int, int]) -> OutcomeMaps:
    """Success, P(encounter) and P(wrap | encounter) maps of one record set."""
    ws = records.workspace
    outside = cell_index(records.object_xy, ws, grid) < 0
    if np.any(outside):
        raise InputError(
            f"object_xy: {int(outside.sum())} object placement(s) lie outside meta.workspace {ws}"
        )
    success, n = rate_map(records.object_xy, records.success, ws, grid)
    enc, _ = rate_map(records.object_xy, records.encountered, ws, grid)
    wrap, n_enc = rate_map(records.object_xy, records.wrapped, ws, grid, where=records.encountered)
    return OutcomeMaps(success, enc, wrap, n, n_enc, ws, (int(grid[0]), int(grid[1])))


def proportion(k: int, n: int, confidence: float = 0.95) -> dict:
    """k successes of n as a rate with its Wilson score interval (NaN when n = 0)."""
    if n == 0:
        return {"rate": float("nan"), "low": float("nan"), "high": float("nan"), "k": 0, "n": 0}
    ci = scipy.stats.binomtest(int(k), int(n)).proportion_ci(confidence, method="wilson")
    return {"rate": k / n, "low": float(ci.low), "high": float(ci.high), "k": int(k), "n": int(n)}


def overall_rates(records: EpisodeRecords) -> dict:
    """Success, P(encounter), P(wrap | encounter) and P(success | wrap) over all episodes."""
    enc = records.encountered
    return {
        "success": proportion(records.success.sum(), records.n_episodes),
        "encounter": proportion(enc.sum(), records.n_episodes),
        "wrap_given_encounter": proportion(records.wrapped[enc].sum(), enc.sum()),
        "success_given_wrap": proportion(
            records.success[records.wrapped].sum(), records.wrapped.sum()
        ),
    }


@dataclasses.dataclass(frozen=True)
class TrialMarks:
    """Outcomes of real-robot (or reality-model) trials, drawn as marks on a success map.

    Attributes:
      object_xy: (N, 2) object positions, metres, in the workspace frame of the map.
      success: (N,) bool.
    """

    object_xy: np.ndarray
    success: np.ndarray

    def __post_init__(self) -> None:
        xy = np.asarray(self.object_xy, dtype=np.float64)
        ok = np.asarray(self.success)
        if xy.ndim != 2 or xy.shape[1] != 2 or not np.all(np.isfinite(xy)):
            raise InputError(f"trial marks: object_xy must be finite (N, 2), got shape {xy.shape}")
        if ok.shape != (xy.shape[0],):
            raise InputError(f"trial marks: success must be ({xy.shape[0]},), got {ok.shape}")
        object.__setattr__(self, "object_xy", xy)
        object.__setattr__(self, "success", ok.astype(bool))


def load_trial_marks(paths: list[str]) -> TrialMarks:
    """Marks from trial logs: each log's `meta` JSON must hold `object_xy` [x, y] and `success`.

    A trial log is read and checked by `jaxiil.triallog.read_trial`. A table `.npz` with arrays
    `object_xy` (N, 2) and `success` (N,) is accepted as well.

    Raises:
      InputError: a file is unreadable, breaks the trial-log format or lacks the keys, naming
        the file and key.
    """
    from jaxiil.triallog import read_trial

    xy, ok = [], []
    for path in paths:
        if not os.path.isfile(path):
            raise InputError(f"{path}: no such trial-log file")
        try:
            with np.load(path, allow_pickle=False) as data:
                names = set(data.files)
                table = {k: data[k] for k in ("object_xy", "success") if k in names}
        except (OSError, ValueError, EOFError) as err:
            raise InputError(f"{path}: not a readable .npz ({err})") from None
        if len(table) == 2 and "meta" not in names:
            pos, hit = np.asarray(table["object_xy"]), np.asarray(table["success"])
            if pos.ndim != 2 or pos.shape[1] != 2 or hit.shape != (pos.shape[0],):
                raise InputError(
                    f"{path}: a marks table needs object_xy (N, 2) and success (N,), got "
                    f"{pos.shape} and {hit.shape}"
                )
            xy.extend(pos.astype(np.float64))
            ok.extend(hit.astype(bool))
            continue
        meta = read_trial(path)["meta"]
        for key in ("object_xy", "success"):
            if meta.get(key) is None:
                raise InputError(f"{path}: meta has no {key!r} (needed to mark it on the map)")
        pos = np.asarray(meta["object_xy"], dtype=np.float64)
        if pos.shape != (2,):
            raise InputError(f"{path}: meta.object_xy must be [x, y], got {meta['object_xy']!r}")
        xy.append(pos)
        ok.append(bool(meta["success"]))
    if not xy:
        raise InputError("trial marks: no trials given")
    return TrialMarks(np.array(xy), np.array(ok))
