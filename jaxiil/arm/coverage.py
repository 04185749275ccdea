"""Workspace coverage: a grid of cells over the base's workspace visited by the arm's projection.

The grid spans the base's workspace grown by a margin on every side (the arm swings beyond
the base). A cell is visited when any node of the arm, projected on the ground plane, lies in
it at one of the control step's samples. The exploration reward counts newly visited cells.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def grid_geometry(lo_xy, hi_xy, margin, cells: int) -> tuple[jax.Array, jax.Array]:
    """Origin (2,) and cell size (2,) of a cells x cells grid over the grown workspace."""
    lo = jnp.asarray(lo_xy) - margin
    hi = jnp.asarray(hi_xy) + margin
    return lo, (hi - lo) / cells


def cell_indices(points_xy: jax.Array, origin: jax.Array, size: jax.Array, cells: int) -> jax.Array:
    """Flat cell index of each point, (m,) int32; -1 for points outside the grid."""
    u = (points_xy - origin[:, None]) / size[:, None]
    inside = jnp.all((u >= 0.0) & (u <= cells), axis=0)
    # a point on the grid's far edge belongs to the last cell
    ij = jnp.minimum(jnp.floor(u).astype(jnp.int32), cells - 1)
    return jnp.where(inside, ij[0] * cells + ij[1], -1)


def visit(
    visited: jax.Array, points_xy: jax.Array, origin: jax.Array, size: jax.Array, cells: int
) -> tuple[jax.Array, jax.Array]:
    """Mark the cells under the points visited.

    Args:
      visited: (cells * cells,) bool.
      points_xy: (2, m) metres.
    Returns:
      (the updated grid, the number of cells newly visited () int32).
    """
    idx = cell_indices(points_xy, origin, size, cells)
    # out-of-grid points scatter to an extra slot that is cut off again
    hit = jnp.zeros(cells * cells + 1, bool).at[jnp.where(idx < 0, cells * cells, idx)].set(True)
    new = visited | hit[:-1]
    return new, jnp.sum(new).astype(jnp.int32) - jnp.sum(visited).astype(jnp.int32)


def fraction(visited: jax.Array) -> jax.Array:
    """Share of cells visited, () float32."""
    return jnp.mean(visited.astype(jnp.float32))
