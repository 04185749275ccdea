"""Baselines (random, raster scan) and the coverage grid."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from jaxiil.arm import baselines, coverage
from jaxiil.arm import config as C


def _integrate(cfg, actions):
    step = cfg.base.speed * cfg.task.control_dt
    lo = np.array([cfg.base.workspace_x[0], cfg.base.workspace_y[0]])
    hi = np.array([cfg.base.workspace_x[1], cfg.base.workspace_y[1]])
    target, path = np.array(cfg.base.start, float), []
    for a in actions:
        target = np.clip(target + np.clip(a[2:], -1, 1) * step, lo, hi)
        path.append(target.copy())
    return np.asarray(path)


def test_raster_scan_sweeps_every_row_of_the_workspace_within_the_default_task_time():
    cfg = C.ArmEnvConfig()
    actions = baselines.raster_actions(cfg, row_spacing=0.06)
    assert actions.shape == (cfg.task.task_steps, 4)
    assert np.all(np.abs(actions) <= 1.0) and np.all(actions[:, :2] == -1.0)
    path = _integrate(cfg, actions)
    moving = np.flatnonzero(np.any(actions[:, 2:] != 0.0, axis=1))
    done_at = (moving[-1] + 1) * cfg.task.control_dt
    assert done_at < cfg.task.task_time  # the whole sweep fits in the task time (about 23 s)
    for y in np.arange(-0.15, 0.151, 0.06):
        on_row = path[np.abs(path[:, 1] - y) < 1e-6]
        assert on_row[:, 0].min() < -0.149 and on_row[:, 0].max() > 0.149, y
    # on a 10 x 10 grid over the workspace, the cells of every row the scan runs along are
    # all visited by the base (2 cm moves per step, 3 cm cells)
    origin, size = coverage.grid_geometry(
        jnp.array([-0.15, -0.15]), jnp.array([0.15, 0.15]), 0.0, 10
    )
    visited, _ = coverage.visit(jnp.zeros(100, bool), jnp.asarray(path.T), origin, size, 10)
    grid = np.asarray(visited).reshape(10, 10)  # [i along x, j along y]
    for y in np.arange(-0.15, 0.151, 0.06):
        j = min(int((y + 0.15) / 0.03), 9)
        assert grid[:, j].all(), y


def test_random_policy_is_uniform_in_the_action_box():
    pol = baselines.random_policy()
    a = np.asarray(
        jax.vmap(pol, in_axes=(0, None))(jax.random.split(jax.random.PRNGKey(0), 2000), 0)
    )
    assert a.shape == (2000, 4) and np.all(np.abs(a) <= 1.0)
    np.testing.assert_allclose(a.mean(axis=0), 0.0, atol=0.05)
    np.testing.assert_allclose(a.var(axis=0), 1.0 / 3.0, rtol=0.1)


def test_coverage_counts_new_cells_once_and_ignores_points_outside():
    origin, size = coverage.grid_geometry(jnp.array([0.0, 0.0]), jnp.array([1.0, 1.0]), 0.0, 4)
    pts = jnp.array([[0.1, 0.1, 0.9, 5.0], [0.1, 0.12, 0.9, 0.5]])
    visited, new = coverage.visit(jnp.zeros(16, bool), pts, origin, size, 4)
    assert int(new) == 2 and int(visited.sum()) == 2
    assert bool(visited[0]) and bool(visited[15])
    visited, new = coverage.visit(visited, pts, origin, size, 4)
    assert int(new) == 0
    assert float(coverage.fraction(visited)) == 2 / 16
