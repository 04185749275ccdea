"""The training program: stages, checkpoints, resume, evaluation, logs and plots.

    run_dir/config.json                  the validated config of the run
    run_dir/<stage>/checkpoints/...      orbax checkpoints (last `keep_checkpoints`)
    run_dir/<stage>/network.json         the network config (export reads it)
    run_dir/<stage>/metrics.csv          one row per iteration
    run_dir/<stage>/curves.png           training curves, drawn when the stage completes
    run_dir/<stage>/complete.json        written last: the stage finished (and its final eval)

A stage is a Python loop over jitted iterations (`jaxiil.agents.train`), one device call each.
A resumed stage restores the newest checkpoint and continues bit for bit as if never stopped.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import jax
import numpy as np

from jaxiil import __version__
from jaxiil.agents import checkpoint, metrics
from jaxiil.agents.config import TrainConfig, config_to_dict
from jaxiil.agents.envs import make_env
from jaxiil.agents.train import STAGES, Context, TrainState, compiled, init_state
from jaxiil.errors import InputError

# keys that may change between a run and its resume without changing what it computes
_RESUMABLE_CHANGES = {
    "loop.exploration_iters",
    "loop.iil_iters",
    "loop.progress",
    "loop.eval_every",
    "loop.checkpoint_every",
    "loop.keep_checkpoints",
}


def network_config(ctx: Context) -> dict[str, Any]:
    """The JSON saved next to the checkpoints: what export and eval need to rebuild the nets."""
    c = ctx.cfg.network
    return {
        "obs_dim": ctx.nets.obs_dim,
        "act_dim": ctx.nets.act_dim,
        "gru_sizes": list(c.gru_sizes),
        "mlp_hidden": list(c.mlp_hidden),
        "critic_gru_sizes": list(c.critic_gru_sizes),
        "critic_mlp_hidden": list(c.critic_mlp_hidden),
        "activation": c.activation,
        "prev_action": c.prev_action,
        "log_std_min": c.log_std_min,
        "log_std_max": c.log_std_max,
        "control_hz": float(getattr(ctx.env, "control_hz", 1.0)),
        "stage": ctx.stage,
        "env": config_to_dict(ctx.cfg.env),
        "jaxiil": __version__,
    }


def _flat_dict(d: Any, prefix: str = "") -> dict[str, Any]:
    if not isinstance(d, dict):
        return {prefix: d}
    out: dict[str, Any] = {}
    for k, v in d.items():
        out.update(_flat_dict(v, f"{prefix}.{k}" if prefix else k))
    return out


def _check_run_config(cfg: TrainConfig, run_dir: Path) -> None:
    """Every invocation on a run directory must use the run's config (up to loop cadences)."""
    path = run_dir / "config.json"
    current = json.loads(json.dumps(config_to_dict(cfg)))
    if path.exists():
        old, new = _flat_dict(json.loads(path.read_text())), _flat_dict(current)
        changed = sorted(
            k
            for k in set(old) | set(new)
            if old.get(k) != new.get(k) and k not in _RESUMABLE_CHANGES
        )
        if changed:
            raise InputError(
                f"{run_dir} was trained with another config: "
                f"{', '.join(changed)} changed (use another --out)"
            )
    checkpoint.write_json_atomic(path, current)


def _shard(state: TrainState, cfg: TrainConfig) -> TrainState:
    """Spread the envs (the collector's leading axis) over the devices; replicate the rest.

    Without `loop.shard_envs` (or with one device) the state is placed on the default device.
    """
    from jax.sharding import Mesh, NamedSharding, PartitionSpec

    devices = jax.devices()
    if not cfg.loop.shard_envs or len(devices) == 1:
        # committed to the device, like a state restored by orbax: fresh and resumed states
        # then have the same jit signature, so a process doing both compiles once
        return jax.device_put(state, devices[0])
    for n, name in ((cfg.loop.num_envs, "num_envs"), (cfg.loop.eval_envs, "eval_envs")):
        if n % len(devices):
            raise InputError(
                f"loop.{name} ({n}) must be a multiple of the {len(devices)} devices "
                "when loop.shard_envs is true"
            )
    mesh = Mesh(np.array(devices), ("envs",))
    collector = jax.device_put(state.collector, NamedSharding(mesh, PartitionSpec("envs")))
    rest = jax.device_put(state.replace(collector=None), NamedSharding(mesh, PartitionSpec()))
    return rest.replace(collector=collector)


def _stage_iters(cfg: TrainConfig, stage: str) -> int:
    return cfg.loop.exploration_iters if stage == "exploration" else cfg.loop.iil_iters


def _row(
    state: TrainState, m: dict[str, Any], dt: float, warm: bool, cfg: TrainConfig, t_start: float
) -> dict[str, Any]:
    steps = cfg.loop.num_envs * cfg.loop.steps_per_iter
    row: dict[str, Any] = {
        "iteration": int(state.iteration),
        "env_steps": int(state.env_steps),
        "updates": int(state.learner.updates),
        "wall_s": time.perf_counter() - t_start,
        "env_steps_per_s": steps / dt,
        "updates_per_s": 0.0 if warm else cfg.loop.updates_per_iter / dt,
    }
    row.update({k: float(v) for k, v in m.items()})
    return row


def run_stage(
    cfg: TrainConfig,
    env: Any,
    stage: str,
    stage_dir: Path,
    resume: bool,
    reference_params: Any = None,
    progress: bool | None = None,
    initial_learner: Any = None,
    warmup_mode: str = "random",
) -> dict[str, Any]:
    """Train one stage to `loop.<stage>_iters` iterations, resuming from its newest checkpoint.

    Args:
        initial_learner: a LearnerState to start from instead of fresh networks (fine-tuning a
            trained run: its actor, critics, temperature and optimiser states continue); a
            checkpoint in `stage_dir` still takes precedence on resume.
        warmup_mode: "random" (uniform actions) or "sample" (the policy's own sampled actions,
            for a policy that is already trained) during the `warmup_iters` iterations.

    Returns:
        {"iterations", "final_eval" (metrics of the last evaluation), "state" (the TrainState)}.
    """
    from tqdm.auto import tqdm

    ctx, fns = compiled(cfg, env, stage)
    n_iters = _stage_iters(cfg, stage)
    key = jax.random.fold_in(jax.random.key(cfg.seed), STAGES.index(stage))
    if warmup_mode not in ("random", "sample"):
        raise ValueError(f"warmup_mode must be 'random' or 'sample', got {warmup_mode!r}")
    state = init_state(ctx, key, reference_params)
    if initial_learner is not None:
        state = state.replace(learner=initial_learner)
    state = _shard(state, cfg)
    ckpt = checkpoint.Checkpointer(stage_dir / "checkpoints", cfg.loop.keep_checkpoints)
    latest = ckpt.latest_step()
    if latest is not None:
        if not resume:
            raise InputError(
                f"{stage_dir} already holds checkpoints: pass --resume to continue "
                "the run, or choose another --out"
            )
        state = ckpt.restore(latest, state)
    checkpoint.write_json_atomic(stage_dir / "network.json", network_config(ctx))
    log = metrics.CsvLog(stage_dir / "metrics.csv", resume_from=latest or 0)
    eval_key = jax.random.fold_in(key, 1_000_003)
    show = cfg.loop.progress if progress is None else progress
    it = int(state.iteration)
    final_eval: dict[str, float] = {}
    t_start = time.perf_counter()
    with tqdm(total=n_iters, initial=it, desc=stage, disable=not show, dynamic_ncols=True) as bar:
        while it < n_iters:
            warm = it < cfg.loop.warmup_iters
            t = time.perf_counter()
            warmup = "warmup_step" if warmup_mode == "random" else "policy_warmup_step"
            state, m = fns[warmup if warm else "train_step"](state)
            m = jax.device_get(m)  # also waits for the iteration: the timing below is honest
            row = _row(state, m, time.perf_counter() - t, warm, cfg, t_start)
            it = row["iteration"]
            if (cfg.loop.eval_every and it % cfg.loop.eval_every == 0) or it == n_iters:
                ev = jax.device_get(
                    fns["evaluate"](state.learner.actor_params, jax.random.fold_in(eval_key, it))
                )
                final_eval = {k: float(v) for k, v in ev.items()}
                row.update({f"eval_{k}": v for k, v in final_eval.items()})
            log.write(row)
            bar.update(1)
            bar.set_postfix(metrics.postfix(row), refresh=False)
            if it % cfg.loop.checkpoint_every == 0 or it == n_iters:
                ckpt.save(it, state, state.learner.actor_params)
    log.close()
    ckpt.close()
    if not final_eval:  # resumed after its last iteration: the same evaluation, recomputed
        ev = jax.device_get(
            fns["evaluate"](state.learner.actor_params, jax.random.fold_in(eval_key, it))
        )
        final_eval = {k: float(v) for k, v in ev.items()}
    checkpoint.write_json_atomic(
        stage_dir / "complete.json", {"iterations": it, "final_eval": final_eval}
    )
    try:
        metrics.plot_curves(
            stage_dir / "metrics.csv", stage_dir / "curves.png", f"{cfg.env.name}: {stage}"
        )
    except Exception as err:  # a plot is a convenience: never lose a finished run to it
        print(f"warning: could not plot {stage_dir / 'curves.png'}: {err}")
    return {"iterations": it, "final_eval": final_eval, "state": state}


def exploration_reference(run_dir: Path) -> Any:
    """The frozen actor of a completed exploration stage of `run_dir`."""
    stage_dir = run_dir / "exploration"
    if not (stage_dir / "complete.json").exists():
        raise InputError(
            f"{run_dir} has no completed exploration stage: run "
            "`--stage exploration` (or `--stage both`) first"
        )
    params, _ = checkpoint.restore_actor(stage_dir / "checkpoints")
    return params


def train(
    cfg: TrainConfig,
    run_dir: str | Path,
    stages: tuple[str, ...] = STAGES,
    resume: bool = False,
    progress: bool | None = None,
) -> dict[str, Any]:
    """Run the stages ("exploration" then "iil", or one of them) into `run_dir`.

    Returns:
        {stage: run_stage's result} for the stages run.
    """
    run_dir = Path(run_dir)
    unknown = [s for s in stages if s not in STAGES]
    if unknown:
        raise InputError(f"unknown stage {unknown[0]!r}; stages: {', '.join(STAGES)}")
    env = make_env(cfg.env.name, cfg.env.kwargs)
    if not resume:  # refuse before writing anything into someone's run
        for stage in stages:
            ckpts = run_dir / stage / "checkpoints"
            if ckpts.is_dir() and any(p.name.isdigit() for p in ckpts.iterdir()):
                raise InputError(
                    f"{run_dir / stage} already holds checkpoints: pass --resume "
                    "to continue the run, or choose another --out"
                )
    run_dir.mkdir(parents=True, exist_ok=True)
    _check_run_config(cfg, run_dir)
    results = {}
    for stage in stages:
        reference = exploration_reference(run_dir) if stage == "iil" else None
        results[stage] = run_stage(cfg, env, stage, run_dir / stage, resume, reference, progress)
        # a later stage of the same invocation must continue its own checkpoints, if any
        resume = True
    return results
