"""Rolling policies out on the blind-grasp env into episode records (the `--run DIR` glue).

The one module of `jaxiil.analysis` that imports JAX (and only when called: the commands import
it after their options are checked). A policy is rolled out deterministically (`tanh(mean)`,
as deployed) in every episode of a `Placements` set at once: `jit(scan(step_batch))` over a
chunk of episodes (`jit(vmap(scan(step)))` for an env without `step_batch`), the chunks
padded to one size so a run compiles once per env and policy.

What a record's step k holds (docs/analysis.md, the record schema):
- `obs`, `positions`, `tip_xy`, `base_xy`: the arm at the start of step k, i.e. the
  configuration that produced the observation the policy acted on (the env auto-resets at an
  episode's end, so the state after the last step is already the next episode's);
- `actions`, `latents`: the policy's output at step k and its GRU state after the update;
- `phase`, `contact_force`, `wrap_angle`, `coverage`: the outcome of step k (the env's info).

Per episode: `encounter_step` is the first step with phase 1; `encounter_location` the env's
arc-length fraction of the first contact; `wrapped` says the arm turned at least `wrap_turns`
around the object after the encounter (or held it through the lift); `success` is the env's
lift test. An episode whose object could not be placed clear of the hanging arm inside its
cell is dropped (counted in meta), and a blown-up simulation ends its episode there
(`valid` stops; counted in meta).
"""

from __future__ import annotations

import inspect
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from jaxiil.analysis.records import EpisodeRecords
from jaxiil.errors import InputError
from jaxiil.xla_options import fast_jit

STAGES = ("exploration", "iil")


# ---- what is rolled out ------------------------------------------------------------------------


@struct.dataclass
class Placements:
    """Per-episode settings, leaves with a leading episode axis E.

    Attributes:
      key: (E,) PRNG keys (placement inside the cell, yaw, auto-reset).
      region_lo, region_hi: (E, 2) the cell the object's centre is drawn in, m.
      radius, mass: (E, 2) [lo, hi] object radius (m) and mass (kg) ranges, drawn at reset.
      cell: (E,) int32 index of the cell (row-major over x then y); seed: (E,) int32.
    """

    key: jax.Array
    region_lo: jax.Array
    region_hi: jax.Array
    radius: jax.Array
    mass: jax.Array
    cell: jax.Array
    seed: jax.Array

    @property
    def n(self) -> int:
        return int(self.cell.shape[0])


def grid_placements(
    region: tuple[float, float, float, float],
    grid: tuple[int, int],
    seeds: int,
    radius: tuple[float, float],
    mass: tuple[float, float],
    seed: int = 0,
) -> Placements:
    """`seeds` episodes in each cell of an nx x ny grid over `region` [x0, x1, y0, y1].

    The keys depend on (seed, cell, episode) only, so two policies rolled out on the same
    placements meet the same objects at the same places.
    """
    nx, ny = grid
    if nx < 1 or ny < 1 or seeds < 1:
        raise InputError(f"grid {list(grid)} and seeds {seeds} must be >= 1")
    x0, x1, y0, y1 = region
    ix, iy = np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij")
    cells = np.repeat(np.arange(nx * ny), seeds)
    ep = np.tile(np.arange(seeds), nx * ny)
    cx, cy = ix.ravel()[cells], iy.ravel()[cells]
    wx, wy = (x1 - x0) / nx, (y1 - y0) / ny
    lo = np.stack([x0 + cx * wx, y0 + cy * wy], axis=1)
    hi = lo + np.array([wx, wy])
    base = jax.random.key(seed)
    keys = jax.vmap(lambda c, e: jax.random.fold_in(jax.random.fold_in(base, c), e))(
        jnp.asarray(cells), jnp.asarray(ep)
    )
    e = cells.size
    return Placements(
        key=keys,
        region_lo=jnp.asarray(lo, jnp.float32),
        region_hi=jnp.asarray(hi, jnp.float32),
        radius=jnp.broadcast_to(jnp.asarray(radius, jnp.float32), (e, 2)),
        mass=jnp.broadcast_to(jnp.asarray(mass, jnp.float32), (e, 2)),
        cell=jnp.asarray(cells, jnp.int32),
        seed=jnp.asarray(ep, jnp.int32),
    )


@dataclass(frozen=True)
class ActorPolicy:
    """A trained actor, deterministic: `action = tanh(mean)`; the latent is its GRU state."""

    nets: Any  # jaxiil.agents.networks.Networks

    @property
    def latent_size(self) -> int:
        return int(sum(self.nets.cfg.gru_sizes))

    def init_carry(self):
        z = self.nets.zero_state()
        return (z.actor, z.prev_action)

    def step(self, params, carry, obs, k):
        from jaxiil.agents import distributions

        actor, prev = carry
        x = self.nets.policy_input(obs, prev)
        actor, (mean, _) = self.nets.actor_step(params, actor, x)
        action = distributions.mode(mean)
        latent = jnp.concatenate(actor, axis=-1) if actor else jnp.zeros((0,), jnp.float32)
        return (actor, action), action, latent


@dataclass(frozen=True, eq=False)
class ScriptedPolicy:
    """An open-loop plan of actions (K, 4), held at its last row; no latent state."""

    plan: np.ndarray

    latent_size = 0

    def init_carry(self):
        return ()

    def step(self, params, carry, obs, k):
        plan = jnp.asarray(self.plan, jnp.float32)
        return carry, plan[jnp.minimum(k, plan.shape[0] - 1)], jnp.zeros((0,), jnp.float32)


def raster_scan(env) -> ScriptedPolicy:
    """The paper's predefined exploration baseline (jaxiil.arm.baselines), as a policy here."""
    from jaxiil.arm.baselines import raster_actions

    cfg = env.config
    return ScriptedPolicy(raster_actions(cfg, n_steps=cfg.task.episode_steps))


# ---- the rollout -------------------------------------------------------------------------------


def _setup(env, base_params, p: Placements, n_steps: int):
    """One episode's params, its reset, whether its object was placed clear of the arm and
    its step keys (n_steps, 2)."""
    from jaxiil.arm import objects

    ranges = base_params.ranges.replace(object_radius=p.radius, object_mass=p.mass)
    params = base_params.replace(region_lo=p.region_lo, region_hi=p.region_hi, ranges=ranges)
    k_reset, k_run = jax.random.split(p.key)
    obs, state = env.reset(k_reset, params)
    gap = jnp.linalg.norm(state.obj.position[:2] - params.base_start[:2])
    need = objects.footprint_radius(state.body) + env.config.arm.radius + params.clearance
    return params, obs, state, gap >= need, jax.random.split(k_run, n_steps)


def _record(obs, state, action, latent, info, alive):
    """What a record keeps of one step (see the module docstring), for one env."""
    from jaxiil.arm import imu

    return {
        "obs": obs[: imu.OBS_SIZE],  # the IMUs (a phase oracle's extra input is in `phase`)
        "actions": action,
        "latents": latent,
        "positions": state.rod.x.T,  # (n+1, 3) at the start of the step
        "base_xy": state.base.position[:2],
        "phase": info["phase"],
        "contact_force": info["contact_force"],
        "wrap_angle": info["wrap_angle"],
        "coverage": info["coverage"],
        "encounter_location": info["encounter_location"],
        "success": info["success"],
        "blowup": info["blowup"],
        "valid": alive,
    }


def _per_episode(state, placed):
    return {
        "object_xy": state.obj.position[:2],
        "object_radius": jnp.max(state.body.parts.radius),
        "object_mass": state.body.mass,
        "placed": placed,
    }


def _episode(env, base_params, policy, n_steps: int, policy_params, p: Placements):
    """One episode of `policy` from a reset at placement `p` (unbatched leaves). Returns a dict
    of per-step arrays (K, ...) and per-episode values."""
    params, obs, state, placed, keys = _setup(env, base_params, p, n_steps)

    def body(carry, inputs):
        state, obs, pc, alive = carry
        k, key = inputs
        pc, action, latent = policy.step(policy_params, pc, obs, k)
        nxt_obs, nxt, _, term, trunc, info = env.step(key, state, action, params)
        out = _record(obs, state, action, latent, info, alive)
        return (nxt, nxt_obs, pc, alive & ~(term | trunc)), out

    carry0 = (state, obs, policy.init_carry(), jnp.ones((), bool))
    _, steps = jax.lax.scan(body, carry0, (jnp.arange(n_steps), keys))
    return steps | _per_episode(state, placed)


def _episodes(
    env, base_params, policy, n_steps: int, policy_params, placements: Placements, kernel="auto"
):
    """The episodes of `placements` (leading axis E) stepped together through the env's
    `step_batch` (the rod batch-minor, several times faster on CPU than `vmap(_episode)`, the
    fallback for envs without it). The same records as `vmap(_episode)`, to float round-off:
    the same resets, keys and per-step outputs, with the episode axis first."""
    step_batch = getattr(env, "step_batch", None)
    if step_batch is None:
        one = lambda p: _episode(env, base_params, policy, n_steps, policy_params, p)  # noqa: E731
        return jax.vmap(one)(placements)
    # `kernel` ("auto": the fused CPU kernel where it builds, the same physics) for an env
    # whose step_batch takes one
    kernel = {"kernel": kernel} if "kernel" in inspect.signature(step_batch).parameters else {}
    setup = lambda p: _setup(env, base_params, p, n_steps)  # noqa: E731
    params, obs, state, placed, keys = jax.vmap(setup)(placements)
    e = obs.shape[0]

    def body(carry, inputs):
        state, obs, pc, alive = carry
        k, key = inputs
        pc, action, latent = jax.vmap(policy.step, in_axes=(None, 0, 0, None))(
            policy_params, pc, obs, k
        )
        nxt_obs, nxt, _, term, trunc, info = step_batch(
            key, state, action, params, params_axis=0, **kernel
        )
        out = jax.vmap(_record)(obs, state, action, latent, info, alive)
        return (nxt, nxt_obs, pc, alive & ~(term | trunc)), out

    carry0 = (state, obs, jax.vmap(lambda _: policy.init_carry())(jnp.arange(e)), jnp.ones(e, bool))
    step_keys = jnp.swapaxes(keys, 0, 1)  # (K, E, 2)
    _, steps = jax.lax.scan(body, carry0, (jnp.arange(n_steps), step_keys))
    steps = jax.tree.map(lambda a: jnp.swapaxes(a, 0, 1), steps)  # (E, K, ...)
    return steps | jax.vmap(_per_episode)(state, placed)


_COMPILED: dict[Any, Callable] = {}


def _compiled(env, policy, n_steps: int) -> Callable:
    """jit(_episodes) for one env, policy and length (cached: a checkpoint's parameters
    are an argument, so every checkpoint of a run reuses one compiled program)."""
    key = (env, policy, n_steps)  # policies hash by identity: one compile per policy object
    if key not in _COMPILED:
        params = env.default_params

        def batch(policy_params, placements):
            return _episodes(env, params, policy, n_steps, policy_params, placements)

        _COMPILED[key] = fast_jit(batch)
    return _COMPILED[key]


def rollout(
    env,
    policy,
    policy_params,
    placements: Placements,
    n_steps: int | None = None,
    chunk: int = 64,
    log: Callable[[str], None] | None = None,
) -> dict[str, np.ndarray]:
    """Roll `policy` out in every episode of `placements`, at most `chunk` per device call.

    Returns:
      numpy arrays with a leading episode axis E (see `_episode`).
    """
    n_steps = env.config.task.episode_steps if n_steps is None else n_steps
    if chunk < 1:
        raise InputError(f"chunk must be >= 1, got {chunk}")
    fn = _compiled(env, policy, n_steps)
    e = placements.n
    # equal chunks of at most `chunk` (72 episodes: 2 x 36, not 64 + 8 padded to 64)
    chunk = -(-e // -(-e // chunk))
    parts = []
    for start in range(0, e, chunk):
        idx = np.arange(start, start + chunk) % e  # a short last chunk padded with repeats
        sub = jax.tree.map(lambda a, i=idx: a[i], placements)
        out = jax.device_get(fn(policy_params, sub))
        n_real = min(chunk, e - start)
        parts.append(jax.tree.map(lambda a, n=n_real: np.asarray(a)[:n], out))
        if log:
            log(f"{start + n_real}/{e} episodes")
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}


def to_records(
    out: dict[str, np.ndarray], placements: Placements, meta: dict, wrap_turns: float = 0.5
) -> EpisodeRecords:
    """Episode records from a rollout's arrays (drops episodes whose object was not placed).

    Args:
      out: `rollout`'s output.
      placements: what was rolled out (cell and seed go into meta).
      meta: the records' meta (policy, object, checkpoint_step, control_hz, workspace, ...).
      wrap_turns: turns around the object after the encounter that count as a wrap.
    """
    keep = np.asarray(out["placed"], bool)
    o = {k: np.asarray(v)[keep] for k, v in out.items()}
    valid = o["valid"].astype(bool)
    phase = np.where(valid, o["phase"], 0).astype(np.int8)
    enc_any = (phase == 1).any(axis=1)
    enc_step = np.where(enc_any, np.argmax(phase == 1, axis=1), -1).astype(np.int32)
    last = valid.sum(axis=1) - 1
    rows = np.arange(valid.shape[0])
    loc = o["encounter_location"][rows, last]
    enc_loc = np.where(enc_any, loc, np.nan).astype(np.float32)
    from_encounter = np.where(enc_any, enc_step, valid.shape[1])[:, None]
    after = valid & (np.arange(valid.shape[1])[None, :] >= from_encounter)
    turns = np.where(after, np.abs(o["wrap_angle"]) / (2 * math.pi), 0.0).max(axis=1)
    lifted = o["success"][rows, last].astype(bool) & valid[rows, last] & enc_any
    turned = enc_any & (turns >= wrap_turns)
    wrapped = turned | lifted
    positions = o["positions"]
    meta = dict(meta)
    meta.update(
        {
            "n_rolled_out": int(keep.size),
            "n_dropped_unplaceable": int((~keep).sum()),
            "n_blowups": int((o["blowup"] & valid).any(axis=1).sum()),
            "n_lift_without_wrap_turns": int((lifted & ~turned).sum()),
            "wrap_turns": wrap_turns,
            "cells": np.asarray(placements.cell)[keep].tolist(),
            "record_timing": "positions/obs at the start of each step; phase, force, wrap after it",
        }
    )
    return EpisodeRecords(
        actions=o["actions"],
        obs=o["obs"],
        latents=o["latents"],
        phase=phase,
        contact_force=np.maximum(o["contact_force"], 0.0),
        positions=positions,
        tip_xy=positions[:, :, -1, :2],
        base_xy=o["base_xy"],
        wrap_angle=o["wrap_angle"],
        coverage=o["coverage"],
        valid=valid,
        object_xy=o["object_xy"],
        encounter_step=enc_step,
        encounter_location=enc_loc,
        wrapped=wrapped,
        success=lifted & wrapped,
        meta=meta,
    )


# ---- trained runs ------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class TrainedStage:
    """One stage of a training run folder: its config, env, networks and checkpoints.

    `average` > 1 makes the actor of a step the mean of the weights of the `average` kept
    checkpoints ending at it (`checkpoint.average_actors`) in place of that checkpoint alone.
    `moving` takes each checkpoint's moving average of the actor (`sac.actor_average_decay`)
    in place of its actor.
    """

    run_dir: Path
    stage: str
    cfg: Any  # jaxiil.agents.config.TrainConfig
    name: str
    steps: tuple[int, ...]
    average: int = 1
    moving: bool = False

    @property
    def checkpoint_dir(self) -> Path:
        return self.run_dir / self.stage / "checkpoints"

    def env(self, shape: str | None = None):
        """The run's env, with the object's shape replaced when `shape` is given."""
        from jaxiil.agents.envs import make_env

        kwargs = dict(self.cfg.env.kwargs)
        if shape is not None:
            kwargs["object"] = {**dict(kwargs.get("object") or {}), "shape": shape}
        return make_env(self.cfg.env.name, kwargs)

    def policy(self, env) -> ActorPolicy:
        from jaxiil.agents.networks import Networks

        return ActorPolicy(
            Networks(int(env.observation_size), int(env.action_size), self.cfg.network)
        )

    def single(self) -> TrainedStage:
        """This stage with each step's actor its own checkpoint (no averaging of any kind)."""
        return replace(self, average=1, moving=False)

    def params(self, step: int) -> Any:
        """The actor of `step` (InputError naming the kept steps if it is not one of them)."""
        from jaxiil.agents.checkpoint import average_actors

        return average_actors(self.checkpoint_dir, self.average, upto=step, moving=self.moving)[0]


def policy_name(cfg) -> str:
    """'MLP' (no GRU), 'RNN' (recurrent, no reference guidance) or 'IIP', from a run's config."""
    if not cfg.network.gru_sizes:
        return "MLP"
    if cfg.iil.schedule == "constant" and cfg.iil.start == 0.0:
        return "RNN"
    return "IIP"


def load_stage(
    run_dir: str | Path,
    stage: str = "iil",
    name: str | None = None,
    average: int = 1,
    moving: bool = False,
) -> TrainedStage:
    """A trained run's stage, checked: config.json, the env name and complete checkpoints.

    `average`, `moving`: see `TrainedStage` (checked against the kept checkpoints when an
    actor is read).

    Raises:
      InputError: not a run folder, or the stage has no checkpoint.
    """
    from jaxiil.agents.program import read_run_config

    run_dir = Path(run_dir)
    if stage not in STAGES:
        raise InputError(f"stage {stage!r}: expected one of {', '.join(STAGES)}")
    path = run_dir / "config.json"
    if not path.is_file():
        raise InputError(f"--run {run_dir}: no config.json (not a jaxiil train run folder)")
    cfg = read_run_config(run_dir)
    if cfg.env.name not in ("blind_grasp", "soft_arm"):
        raise InputError(f"--run {run_dir}: env {cfg.env.name!r} is not the blind-grasp task")
    ckpts = run_dir / stage / "checkpoints"
    steps = (
        tuple(sorted(int(p.name) for p in ckpts.iterdir() if p.name.isdigit()))
        if ckpts.is_dir()
        else ()
    )
    if not steps:
        raise InputError(f"--run {run_dir}: stage {stage!r} has no checkpoint in {ckpts}")
    return TrainedStage(run_dir, stage, cfg, name or policy_name(cfg), steps, average, moving)


def select_steps(available: Sequence[int], spec: str) -> list[int]:
    """`last`, `all`, or comma-separated steps (each must exist) -> sorted steps."""
    available = sorted(available)
    if spec == "last":
        return available[-1:]
    if spec == "all":
        return available
    try:
        wanted = sorted({int(s) for s in spec.split(",") if s.strip()})
    except ValueError:
        raise InputError(
            f"--checkpoints {spec!r}: expected last, all or steps like 25,50"
        ) from None
    missing = [s for s in wanted if s not in available]
    if missing or not wanted:
        raise InputError(
            f"--checkpoints {spec!r}: no checkpoint {missing or spec}; "
            f"kept: {', '.join(map(str, available))}"
        )
    return wanted
