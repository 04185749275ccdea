"""Baseline policies of the blind-grasp task, and a rollout helper.

- random: actions uniform in [-1, 1]^4 at every control step;
- raster scan: the base sweeps the workspace in a boustrophedon (rows along x, `row_spacing`
  apart, starting at the (-x, -y) corner) at full speed, tendons released. It is open loop:
  the target it commands is integrated here exactly as the env integrates it, so it knows
  where the target is without observing anything. It is the paper's predefined exploration
  baseline (Fig. 7A): coverage without any reaction to contact.

A policy here is a function `(key, step_index) -> action (4,)`, pure, so a whole episode is a
`lax.scan` (`rollout`).
"""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np

from jaxiil.arm.config import ArmEnvConfig


def random_policy() -> Callable:
    """Uniform actions in [-1, 1]^4."""

    def policy(key, k):
        return jax.random.uniform(key, (4,), minval=-1.0, maxval=1.0)

    return policy


def raster_actions(
    cfg: ArmEnvConfig, row_spacing: float = 0.06, tendons=(-1.0, -1.0), n_steps: int | None = None
) -> np.ndarray:
    """The raster scan's actions for one episode, (n_steps, 4) (default: the task steps).

    Args:
      cfg: the env config (workspace, start, speed, control rate).
      row_spacing: metres between rows.
      tendons: the two tendon commands held throughout.
      n_steps: control steps to plan.
    """
    bc, task = cfg.base, cfg.task
    n_steps = task.task_steps if n_steps is None else n_steps
    (x0, x1), (y0, y1) = bc.workspace_x, bc.workspace_y
    rows = np.arange(y0, y1 + 1e-9, row_spacing)
    waypoints = [(x0, y0)]
    for i, y in enumerate(rows):
        xs = (x0, x1) if i % 2 == 0 else (x1, x0)
        waypoints += [(xs[0], y), (xs[1], y)]
    step = bc.speed * task.control_dt
    target = np.array(bc.start, float)
    out = np.zeros((n_steps, 4))
    out[:, 0], out[:, 1] = tendons
    w = 0
    for k in range(n_steps):
        while w < len(waypoints) and np.linalg.norm(np.asarray(waypoints[w]) - target) < 1e-9:
            w += 1
        if w >= len(waypoints):
            break
        cmd = np.clip((np.asarray(waypoints[w]) - target) / step, -1.0, 1.0)
        out[k, 2:] = cmd
        target = np.clip(target + cmd * step, [x0, y0], [x1, y1])
    return out


def raster_policy(cfg: ArmEnvConfig, row_spacing: float = 0.06, tendons=(-1.0, -1.0)) -> Callable:
    """The raster scan as a policy `(key, k) -> action`; after the plan it holds still."""
    plan = jnp.asarray(
        raster_actions(cfg, row_spacing, tendons, cfg.task.episode_steps), jnp.float32
    )

    def policy(key, k):
        return plan[jnp.minimum(k, plan.shape[0] - 1)]

    return policy


def rollout(env, params, key: jax.Array, policy: Callable, n_steps: int):
    """Run `policy` for n_steps control steps from a reset (auto-resets included).

    Returns:
      (final state, per-step outputs stacked on a leading axis: dict with obs, action,
       reward, terminated, truncated and every info key).
    """
    k_reset, k_run = jax.random.split(key)
    obs, state = env.reset(k_reset, params)

    def body(carry, inputs):
        state, k_ep = carry
        key, k = inputs
        k_act, k_step = jax.random.split(key)
        action = policy(k_act, k_ep)
        obs, state, reward, term, trunc, info = env.step(k_step, state, action, params)
        k_ep = jnp.where(term | trunc, 0, k_ep + 1)
        out = dict(info, obs=obs, action=action, reward=reward, terminated=term, truncated=trunc)
        return (state, k_ep), out

    keys = jax.random.split(k_run, n_steps)
    (state, _), outs = jax.lax.scan(
        body, (state, jnp.zeros((), jnp.int32)), (keys, jnp.arange(n_steps))
    )
    return state, outs
