"""Workspace coverage: the fraction of workspace grid cells an arm tip has visited.

The exploration objective of the paper partitions the planar workspace into grid cells and
rewards visiting new ones; the coverage rate (cr, Fig. 7A) is that fraction at the end of an
episode. Here it is recomputed from the recorded tip path, so that every policy — learned or a
predefined raster scan — is measured by the same ruler whatever its environment reported.
"""

from __future__ import annotations

import numpy as np

from jaxiil.analysis.records import EpisodeRecords
from jaxiil.errors import InputError


def cell_index(
    xy: np.ndarray, workspace: tuple[float, float, float, float], grid: tuple[int, int]
) -> np.ndarray:
    """Flat cell index of each point, -1 outside the workspace.

    Args:
      xy: (..., 2) points, metres.
      workspace: (x_min, x_max, y_min, y_max).
      grid: (nx, ny) cells along x and y.

    Returns:
      (...) int index iy * nx + ix, or -1.
    """
    nx, ny = _check_grid(grid)
    x0, x1, y0, y1 = workspace
    fx = (xy[..., 0] - x0) / (x1 - x0)
    fy = (xy[..., 1] - y0) / (y1 - y0)
    inside = (fx >= 0) & (fx <= 1) & (fy >= 0) & (fy <= 1) & np.isfinite(fx) & np.isfinite(fy)
    # a point exactly on the far edge belongs to the last cell, not to a cell past it
    ix = np.clip(np.floor(np.nan_to_num(fx) * nx).astype(np.int64), 0, nx - 1)
    iy = np.clip(np.floor(np.nan_to_num(fy) * ny).astype(np.int64), 0, ny - 1)
    return np.where(inside, iy * nx + ix, -1)


def coverage_curve(
    xy: np.ndarray,
    valid: np.ndarray,
    workspace: tuple[float, float, float, float],
    grid: tuple[int, int],
) -> np.ndarray:
    """Fraction of cells visited up to and including each step.

    Args:
      xy: (E, K, 2) tip positions.
      valid: (E, K) prefix mask.
      workspace: (x_min, x_max, y_min, y_max).
      grid: (nx, ny).

    Returns:
      (E, K) non-decreasing coverage in [0, 1]; padded steps repeat the last valid value.
    """
    nx, ny = _check_grid(grid)
    cells = cell_index(xy, workspace, grid)
    cells = np.where(valid, cells, -1)
    e_count, k_count = valid.shape
    n_cells = nx * ny
    # the step at which each (episode, cell) is first visited; K means never
    first = np.full((e_count, n_cells), k_count, dtype=np.int64)
    e_idx, k_idx = np.nonzero(cells >= 0)
    np.minimum.at(first, (e_idx, cells[e_idx, k_idx]), k_idx)
    new_per_step = np.zeros((e_count, k_count + 1))
    np.add.at(new_per_step, (np.repeat(np.arange(e_count), n_cells), first.ravel()), 1.0)
    return np.cumsum(new_per_step[:, :k_count], axis=1) / n_cells


def coverage_rate(records: EpisodeRecords, grid: tuple[int, int] = (10, 10)) -> np.ndarray:
    """(E,) fraction of workspace cells the tip visited during each episode."""
    curve = coverage_curve(records.tip_xy, records.valid, records.workspace, grid)
    return curve[np.arange(records.n_episodes), records.lengths - 1]


def pre_encounter_coverage_rate(
    records: EpisodeRecords, grid: tuple[int, int] = (10, 10)
) -> np.ndarray:
    """(E,) coverage reached before the first contact (the whole episode if none).

    Exploration ends at the encounter, so this measures the exploration itself rather than
    where the arm happened to stop.
    """
    curve = coverage_curve(records.tip_xy, records.valid, records.workspace, grid)
    last = np.where(records.encountered, records.encounter_step - 1, records.lengths - 1)
    out = curve[np.arange(records.n_episodes), np.maximum(last, 0)]
    return np.where(last < 0, 0.0, out)


def _check_grid(grid: tuple[int, int]) -> tuple[int, int]:
    nx, ny = (int(g) for g in grid)
    if nx < 1 or ny < 1:
        raise InputError(f"grid: need at least one cell along x and y, got {tuple(grid)}")
    return nx, ny
