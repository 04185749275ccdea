"""The training program: stages, checkpoints, resume, evaluation, logs and plots.

    run_dir/config.json                  the validated config of the run
    run_dir/<stage>/checkpoints/...      orbax checkpoints (last `keep_checkpoints`)
    run_dir/<stage>/network.json         the network config (export reads it)
    run_dir/<stage>/metrics.csv          one row per iteration
    run_dir/<stage>/curves.png           training curves, drawn when the stage completes
    run_dir/<stage>/complete.json        written last: the stage finished (and its final eval)

A stage is a Python loop over jitted iterations (`jaxiil.agents.train`), one device call each.
A resumed stage restores the newest checkpoint and continues bit for bit as if never stopped;
a completed stage (complete.json, as many iterations as the config asks) is not run again: not
compiled, not evaluated, its metrics.csv untouched.

Which config keys a resumed run may change depends on what it has already trained (see
`resume_changes`): a stage has started once it holds a checkpoint.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import jax
import numpy as np

from jaxiil import __version__
from jaxiil.agents import checkpoint, env_files, metrics, moving_average
from jaxiil.agents.config import TrainConfig, config_from_dict, config_to_dict
from jaxiil.agents.envs import make_env
from jaxiil.agents.networks import widen_actor_input
from jaxiil.agents.train import STAGES, Context, TrainState, compiled, init_state
from jaxiil.errors import InputError

# keys that change nothing that was trained: the display, the evaluation and checkpoint
# cadences, and the length of the last stage
_ALWAYS_RESUMABLE = frozenset({
    "loop.progress",
    "loop.eval_every",
    "loop.checkpoint_every",
    "loop.keep_checkpoints",
    "loop.iil_iters",
    # the actor's moving average never enters training: switched on at a resume it starts
    # from the restored actor (`_restore`), switched off it is dropped
    "sac.actor_average_decay",
})  # fmt: skip


# the late learning-rate decay (jaxiil.agents.lr_schedule): the updates before its start are
# the same whatever these say, so a run may take them up (or change them) until then
_LR_DECAY_KEYS = frozenset({
    "sac.lr_decay",
    "sac.lr_decay_start",
    "sac.lr_decay_env_steps",
    "sac.lr_final_scale",
})  # fmt: skip


# the grasp term's late fall (jaxiil.agents.iil.grasp_weight): the same, within the iil stage
_GRASP_DECAY_KEYS = frozenset({
    "iil.grasp_decay",
    "iil.grasp_decay_start",
    "iil.grasp_decay_env_steps",
    "iil.grasp_final_weight",
})  # fmt: skip


def resume_changes(
    key: str, started: set[str], before_decay: bool = False, before_grasp_decay: bool = False
) -> bool:
    """Whether the dotted config key `key` may change when the stages in `started` hold
    checkpoints (the rule `jaxiil train --resume` applies).

    - the display, the evaluation and checkpoint cadences and `loop.iil_iters`: always (no
      trained number depends on them; the CSV's eval rows follow the cadence in force);
    - `loop.exploration_iters` and the `iil` and `guide` sections: until the iil stage starts
      (the exploration stage never reads them; its length fixes the reference);
    - the learning-rate decay keys (`sac.lr_decay*`): while `before_decay`, i.e. no started
      stage has trained past the decay's start under the old config or the new one, so that
      a run can be branched off at a checkpoint into a decay (docs/training.md);
    - the grasp decay keys (`iil.grasp_decay*`): while `before_grasp_decay`, i.e. the iil
      stage has not trained past that decay's start under either config (the same branching);
    - everything else (env, networks, replay, SAC, the other loop sizes, the seed): until a
      stage starts, since both stages read them and config.json must describe what was
      trained.
    """
    if key in _ALWAYS_RESUMABLE or (key in _LR_DECAY_KEYS and before_decay):
        return True
    if key in _GRASP_DECAY_KEYS and before_grasp_decay:
        return True
    if key == "loop.exploration_iters" or key.startswith(("iil.", "guide.")):
        return "iil" not in started
    return not started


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
        # the critics' privileged inputs (0: none): shapes the critics a restore expects
        "critic_privileged_dim": ctx.nets.privileged_dim,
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


def _newest_checkpoint(stage_dir: Path) -> int | None:
    """The iteration of the newest complete checkpoint in `stage_dir`, None without one."""
    ckpts = stage_dir / "checkpoints"
    if not ckpts.is_dir():
        return None
    # orbax names a complete checkpoint by its step alone (a partial one has a suffix)
    return max((int(p.name) for p in ckpts.iterdir() if p.name.isdigit()), default=None)


def _has_checkpoint(stage_dir: Path) -> bool:
    return _newest_checkpoint(stage_dir) is not None


def started_stages(run_dir: Path) -> set[str]:
    """The stages of `run_dir` that hold a complete checkpoint."""
    return {stage for stage in STAGES if _has_checkpoint(run_dir / stage)}


def read_run_config(run_dir: str | Path) -> TrainConfig:
    """The validated config a run was trained with (its config.json), checked against the env
    config files it recorded (`env_files`): the one reader of a finished or running run.

    Raises:
      InputError: no config.json, invalid JSON or config, or a recorded env file changed.
    """
    run_dir = Path(run_dir)
    path = run_dir / "config.json"
    if not path.is_file():
        raise InputError(f"{run_dir}: no config.json (not a `jaxiil train` run directory)")
    try:
        cfg = config_from_dict(json.loads(path.read_text()))
    except json.JSONDecodeError as err:
        raise InputError(f"{path}: not valid JSON ({err.msg})") from None
    env_files.check(run_dir)  # the task it trained on, not an edited file of the same name
    return cfg


def _check_run_config(cfg: TrainConfig, run_dir: Path) -> None:
    """Every invocation on a run directory must use the run's config, up to the keys that
    `resume_changes` allows at this point of the run."""
    path = run_dir / "config.json"
    current = json.loads(json.dumps(config_to_dict(cfg)))
    if path.exists():
        saved = json.loads(path.read_text())
        old, new = _flat_dict(saved), _flat_dict(current)
        started = started_stages(run_dir)
        try:
            trained = config_from_dict(saved)
        except InputError:  # a key this version no longer reads: the decay keys stay fixed too
            trained = None
        before_decay = trained is not None and _before_decay(trained, cfg, run_dir)
        before_grasp_decay = trained is not None and _before_grasp_decay(trained, cfg, run_dir)
        # a key added by a later version (absent from an older run's config.json) at its
        # default value is what that run was trained with: not a change
        defaults = _flat_dict(json.loads(json.dumps(config_to_dict(TrainConfig()))))
        changed = sorted(
            k
            for k in set(old) | set(new)
            if old.get(k) != new.get(k)
            and not (k not in old and k in defaults and new.get(k) == defaults[k])
            and not resume_changes(k, started, before_decay, before_grasp_decay)
        )
        if changed:
            what = " and ".join(s for s in STAGES if s in started)
            noun = "stages" if len(started) > 1 else "stage"
            raise InputError(
                f"{run_dir} was trained with another config: {', '.join(changed)} changed "
                f"after its {what} {noun} started (use another --out)"
            )
        env_files.check(run_dir)
    checkpoint.write_json_atomic(path, current)
    env_files.record(cfg.env.kwargs, run_dir)


def _before_decay(old: TrainConfig, new: TrainConfig, run_dir: Path) -> bool:
    """Whether every started stage of `run_dir` stops (its newest checkpoint) at or before
    the learning-rate decay's start under both configs: its updates saw the full rates."""
    per_iter = old.loop.num_envs * old.loop.steps_per_iter
    begins = min(old.sac.lr_decay_begins, new.sac.lr_decay_begins)
    done = [_newest_checkpoint(run_dir / stage) or 0 for stage in STAGES]
    return max(done) * per_iter <= begins


def _before_grasp_decay(old: TrainConfig, new: TrainConfig, run_dir: Path) -> bool:
    """Whether the iil stage of `run_dir` stops (its newest checkpoint) at or before the grasp
    decay's start under both configs: its updates saw the full grasp weight. The exploration
    stage never reads the iil section."""
    per_iter = old.loop.num_envs * old.loop.steps_per_iter
    begins = min(old.iil.grasp_decay_begins, new.iil.grasp_decay_begins)
    return (_newest_checkpoint(run_dir / "iil") or 0) * per_iter <= begins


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
    anchor_params: Any = None,
) -> dict[str, Any]:
    """Train one stage to `loop.<stage>_iters` iterations, resuming from its newest checkpoint.

    Args:
        initial_learner: a LearnerState to start from instead of fresh networks (fine-tuning a
            trained run: its actor, critics, temperature and optimiser states continue); a
            checkpoint in `stage_dir` still takes precedence on resume.
        warmup_mode: "random" (uniform actions) or "sample" (the policy's own sampled actions,
            for a policy that is already trained) during the `warmup_iters` iterations.
        anchor_params: the frozen actor of an anchored fine-tuning (`finetune.anchor_weight`
            > 0; `jaxiil.reality.finetune`), saved in the stage's checkpoints with the rest.

    A stage already complete (complete.json for at least `loop.<stage>_iters` iterations, at
    its newest checkpoint) is only restored: nothing is compiled, evaluated or logged again.

    Returns:
        {"iterations", "final_eval" (metrics of the last evaluation), "state" (the TrainState)}.
    """
    from tqdm.auto import tqdm

    ctx, fns = compiled(cfg, env, stage)
    n_iters = _stage_iters(cfg, stage)
    key = jax.random.fold_in(jax.random.key(cfg.seed), STAGES.index(stage))
    if warmup_mode not in ("random", "sample"):
        raise ValueError(f"warmup_mode must be 'random' or 'sample', got {warmup_mode!r}")
    state = init_state(ctx, key, reference_params, anchor_params)
    if initial_learner is not None:
        state = state.replace(learner=initial_learner)
        if state.actor_average is not None:  # the average starts from the actor trained on
            state = state.replace(actor_average=moving_average.init(initial_learner.actor_params))
    state = _shard(state, cfg)
    ckpt = checkpoint.Checkpointer(stage_dir / "checkpoints", cfg.loop.keep_checkpoints)
    latest = ckpt.latest_step()
    if latest is not None:
        if not resume:
            raise InputError(
                f"{stage_dir} already holds checkpoints: pass --resume to continue "
                "the run, or choose another --out"
            )
        state = _restore(ckpt, latest, state)
        done = _completed(stage_dir, latest, n_iters)
        if done is not None:
            ckpt.close()
            return {**done, "state": state}
    # a completed stage asked for more iterations is no longer complete: if it is killed
    # before it completes again, the iil stage must not take its newest actor as the reference
    (stage_dir / "complete.json").unlink(missing_ok=True)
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
            # one program for warm-up and training (the flags are traced): one compile
            random_actions = np.asarray(warm and warmup_mode == "random")
            state, m = fns["iterate"](state, random_actions, np.asarray(not warm))
            m = jax.device_get(m)  # also waits for the iteration: the timing below is honest
            row = _row(state, m, time.perf_counter() - t, warm, cfg, t_start)
            it = row["iteration"]
            if (cfg.loop.eval_every and it % cfg.loop.eval_every == 0) or it == n_iters:
                k_eval = jax.random.fold_in(eval_key, it)
                ev = jax.device_get(fns["evaluate"](state.learner.actor_params, k_eval))
                final_eval = {k: float(v) for k, v in ev.items()}
                row.update({f"eval_{k}": v for k, v in final_eval.items()})
                if state.actor_average is not None:  # the same envs: a paired comparison
                    ev = jax.device_get(fns["evaluate"](state.actor_average, k_eval))
                    row.update({f"eval_average_{k}": float(v) for k, v in ev.items()})
            log.write(row)
            bar.update(1)
            bar.set_postfix(metrics.postfix(row), refresh=False)
            if it % cfg.loop.checkpoint_every == 0 or it == n_iters:
                ckpt.save(it, state, state.learner.actor_params, state.actor_average)
    log.close()
    ckpt.close()
    if not final_eval:  # resumed after its last iteration: its evaluation is in the CSV
        final_eval = _logged_eval(stage_dir / "metrics.csv", it)
    if not final_eval:  # nothing trained (no iteration) or no row: evaluate now, once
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


def _restore(ckpt: checkpoint.Checkpointer, step: int, state: TrainState) -> TrainState:
    """The state saved under `step`, shaped like `state`, also across a change of
    `sac.actor_average_decay` between on and off (the average's leaves come last in the
    state): a checkpoint written without an average starts it from its own actor, one written
    with an average, resumed without, drops it."""
    try:
        return ckpt.restore(step, state)
    except InputError as err:
        if state.actor_average is None:
            other = state.replace(actor_average=state.learner.actor_params)
        else:
            other = state.replace(actor_average=None)
        try:
            restored = ckpt.restore(step, other)
        except InputError:
            raise err from None
    if state.actor_average is None:
        return restored.replace(actor_average=None)
    print(
        f"{ckpt.directory}/{step} holds no moving average of the actor (written without "
        "sac.actor_average_decay): the average starts from its actor"
    )
    return restored.replace(actor_average=moving_average.init(restored.learner.actor_params))


def _completed(stage_dir: Path, latest: int, n_iters: int) -> dict[str, Any] | None:
    """complete.json's record if the stage is done at checkpoint `latest`, else None."""
    path = stage_dir / "complete.json"
    if not path.exists():
        return None
    done = json.loads(path.read_text())
    if done.get("iterations") != latest or latest < n_iters:
        return None
    return {"iterations": latest, "final_eval": done.get("final_eval", {})}


def _logged_eval(csv_path: Path, iteration: int) -> dict[str, float]:
    """The evaluation logged in the CSV row of `iteration` ({} if none); 6 significant digits
    (the CSV's), NaN where the row is empty."""
    data = metrics.read_csv(csv_path) if csv_path.exists() else {}
    rows = [i for i, it in enumerate(data.get("iteration", [])) if it == iteration]
    if not rows:
        return {}
    row = {k: v[rows[-1]] for k, v in data.items()}
    ev = {k[len("eval_") :]: row[k] for k in metrics.EVAL_COLUMNS}
    return ev if not all(np.isnan(v) for v in ev.values()) else {}


def _check_reference_network(stage_dir: Path, env: Any, network: Any) -> None:
    """Refuse an exploration stage whose actor is another network than `network` (the iil
    stage's `NetworkConfig`): the iil stage runs the reference through its own network (the
    paper: the same architecture), and a reference copied from a run of another config
    (`--reference`) may not be it. Reads network.json only; a stage without one (older than it)
    passes.

    Raises:
      InputError: naming each network.json key that differs, with both values.
    """
    net_path = stage_dir / "network.json"
    if not net_path.exists():
        return
    saved = json.loads(net_path.read_text())
    # the keys that shape the actor or what it does with its outputs
    wanted = {
        "act_dim": int(env.action_size),
        "gru_sizes": list(network.gru_sizes),
        "mlp_hidden": list(network.mlp_hidden),
        "activation": network.activation,
        "prev_action": network.prev_action,
        "log_std_min": network.log_std_min,
        "log_std_max": network.log_std_max,
    }
    differ = [k for k, v in wanted.items() if k in saved and saved[k] != v]
    if differ:
        what = ", ".join(f"{k} {saved[k]} (this config: {wanted[k]})" for k in differ)
        raise InputError(
            f"{stage_dir}: the exploration reference is another actor network: {what}; "
            "the iil stage runs it through its own, so train the reference with this "
            "config's network section"
        )


def exploration_reference(run_dir: Path, env: Any, network: Any = None) -> Any:
    """The frozen actor of a completed exploration stage of `run_dir`, for the iil stage on `env`.

    The reference must read that env's observations. One difference is bridged: a
    reference trained blind (the 36 IMU numbers) for an env that appends the privileged phase
    (`sensors.phase_oracle`) is widened with zero weights on the phase
    (`networks.widen_actor_input`), so it acts as it did, whatever the phase says.
    With `network` (the iil stage's `NetworkConfig`) the reference's actor must also be that
    network (`_check_reference_network`).
    """
    stage_dir = run_dir / "exploration"
    if not (stage_dir / "complete.json").exists():
        raise InputError(
            f"{run_dir} has no completed exploration stage: run "
            "`--stage exploration` (or `--stage both`) first"
        )
    if network is not None:
        _check_reference_network(stage_dir, env, network)
    params, _ = checkpoint.restore_actor(stage_dir / "checkpoints")
    net_path = stage_dir / "network.json"
    if not net_path.exists():  # a run older than network.json: nothing to compare
        return params
    saved = json.loads(net_path.read_text())
    trained_on = int(saved["obs_dim"])
    obs_dim = int(env.observation_size)
    if trained_on == obs_dim:
        return params
    sensors = getattr(getattr(env, "config", None), "sensors", None)
    if obs_dim == trained_on + 1 and getattr(sensors, "phase_oracle", False):
        return widen_actor_input(params, at=trained_on)
    raise InputError(
        f"{stage_dir}: the exploration reference reads {trained_on} observation components, "
        f"the iil stage's env gives {obs_dim}; train the reference on this env "
        "(`--stage exploration`) or copy one that reads the same observations"
    )


def _reference_stage(source: str | Path) -> Path:
    """The exploration stage folder of run `source`, which must have completed."""
    src = Path(source) / "exploration"
    if not (src / "complete.json").is_file():
        raise InputError(
            f"--reference {source}: no completed exploration stage there "
            f"({src / 'complete.json'} is missing)"
        )
    return src


def copy_reference(source: str | Path, run_dir: Path) -> None:
    """Put the completed exploration stage of run `source` into `run_dir` as its reference.

    The iil stage of one config often trains against the reference another config trained
    (the CPU runs all use `cpu_touch_iil.yaml`'s), and a run directory holds one config, so the
    stage is copied in: the run then stands alone (`--resume`, `jaxiil eval --stage
    exploration`, `export`), whatever becomes of `source`. The checkpoints' files are
    hard-linked where the file system allows (orbax never rewrites them) and the rest copied; the
    copy is made under a temporary name and renamed, so a kill leaves either all of it or none.
    A `run_dir` that already holds the same stage (a resumed run given the same reference) is
    left as it is.

    Raises:
      InputError: `source` has no completed exploration stage, or `run_dir` holds another one.
    """
    import os
    import shutil

    src, dst = _reference_stage(source), run_dir / "exploration"
    if dst.exists():
        same = all(
            (dst / name).is_file() and (dst / name).read_bytes() == (src / name).read_bytes()
            for name in ("complete.json", "network.json")
        ) and _newest_checkpoint(dst) == _newest_checkpoint(src)
        if not same:
            raise InputError(
                f"--reference {source}: {dst} already holds another exploration stage; "
                "leave out --reference to keep it, or choose another --out"
            )
        return

    def link_or_copy(a: str, b: str) -> None:
        if f"{os.sep}checkpoints{os.sep}" in a:  # written once: a link is a copy
            try:
                os.link(a, b)
                return
            except OSError:  # another file system, or links not allowed
                pass
        shutil.copy2(a, b)  # metrics.csv grows in place if the source stage is resumed

    run_dir.mkdir(parents=True, exist_ok=True)
    partial = run_dir / ".exploration.partial"
    shutil.rmtree(partial, ignore_errors=True)  # a copy a kill interrupted
    shutil.copytree(src, partial, copy_function=link_or_copy)
    partial.rename(dst)


def train(
    cfg: TrainConfig,
    run_dir: str | Path,
    stages: tuple[str, ...] | None = None,
    resume: bool = False,
    progress: bool | None = None,
    reference: str | Path | None = None,
) -> dict[str, Any]:
    """Run the stages ("exploration" then "iil", or one of them) into `run_dir`.

    Args:
        stages: default `cfg.stages`: both, or the iil stage alone for a config whose iil
            stage does not use the exploration reference (the SAC ablations).
        reference: another run whose completed exploration stage the iil stage trains
            against (`copy_reference`); only with the iil stage alone, of a config that uses it.

    Returns:
        {stage: run_stage's result} for the stages run.
    """
    run_dir = Path(run_dir)
    if cfg.uses_anchor:
        raise InputError(
            f"finetune.anchor_weight ({cfg.finetune.anchor_weight}) anchors a fine-tuning to the "
            "trained policy it starts from (`jaxiil gap adapt --anchor-weight`): a training "
            "run has none; leave it 0"
        )
    stages = cfg.stages if stages is None else tuple(stages)
    unknown = [s for s in stages if s not in STAGES]
    if unknown:
        raise InputError(f"unknown stage {unknown[0]!r}; stages: {', '.join(STAGES)}")
    env = make_env(cfg.env.name, cfg.env.kwargs)
    if not resume:  # refuse before writing anything into someone's run
        for stage in stages:
            if _has_checkpoint(run_dir / stage):
                raise InputError(
                    f"{run_dir / stage} already holds checkpoints: pass --resume "
                    "to continue the run, or choose another --out"
                )
    if reference is not None:
        if stages != ("iil",):
            raise InputError(
                "--reference gives the iil stage the exploration stage of another run: "
                "use it with --stage iil"
            )
        if not cfg.uses_reference:
            raise InputError(
                "--reference: this config's iil stage uses no exploration reference "
                "(iil.start or iil.exploration_weight is 0, and iil.init_from_reference is false)"
            )
        # before anything is written into run_dir: a stage that is there and fits
        _check_reference_network(_reference_stage(reference), env, cfg.network)
    run_dir.mkdir(parents=True, exist_ok=True)
    _check_run_config(cfg, run_dir)
    if reference is not None:
        copy_reference(reference, run_dir)
    results = {}
    for stage in stages:
        uses = stage == "iil" and cfg.uses_reference
        actor = exploration_reference(run_dir, env, cfg.network) if uses else None
        results[stage] = run_stage(cfg, env, stage, run_dir / stage, resume, actor, progress)
        # a later stage of the same invocation must continue its own checkpoints, if any
        resume = True
    return results
