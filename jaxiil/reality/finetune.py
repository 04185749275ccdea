"""Fine-tuning a trained IIP on mapped observations: the paper's second adaptation stage.

The run's newest checkpoint of a stage (`iil` by default) is restored whole on the learner's
side: actor, twin critics, target critics, temperature, the optimiser states and the update
count (so the IIL assignment schedule continues where it stopped), and the frozen exploration
reference. Recurrent SAC with that stage's objective then continues in another env, normally
`MappedEnv(reality model, frozen mapper)`: the networks and their sizes are the run's own
(architecture unchanged); only the weights move. The replay buffer starts empty and is first
filled with the policy's own sampled actions (`warmup_mode="sample"`), not random ones.

An anchor (`anchor={"anchor_weight": W, "anchor_phases": "grasp"|"all"}`, the config's
`finetune` section; jaxiil.agents.losses) adds to the actor loss W times the distance of the
fine-tuned actor's deterministic action to the starting actor's, on the transitions after the
first contact (or on all): without the grasp guide that held the grasp during training, the
shaping rewards otherwise pull the policy off it (docs/adaptation.md, "Anchored fine-tuning").
The anchor is the restored learner's actor, frozen; it is saved in every checkpoint of the
fine-tuning run with the rest of the state, so `resume` continues with the same anchor.

    out_dir/config.json       the fine-tuning config (the run's, with the new env and loop)
    out_dir/finetune/...      a stage directory like the trainer's (checkpoints, network.json,
                              metrics.csv, complete.json): `jaxiil export --run out_dir` reads it
    out_dir/source.json       the run, stage and step it started from
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import jax
import orbax.checkpoint as ocp

from jaxiil.agents import checkpoint, program
from jaxiil.agents.config import TrainConfig, config_to_dict, replace
from jaxiil.agents.envs import make_env
from jaxiil.agents.train import LearnerState, init_learner, make_context
from jaxiil.errors import InputError

FINETUNE_STAGE_DIR = "finetune"


def load_run_config(run_dir: str | Path) -> TrainConfig:
    """The validated config a run was trained with (`program.read_run_config`)."""
    return program.read_run_config(run_dir)


def pick_stage(run_dir: str | Path, stage: str | None = None) -> str:
    """`stage`, or the run's most advanced stage with a checkpoint (iil, else exploration)."""
    stages = [stage] if stage else ["iil", "exploration"]
    for s in stages:
        ckpts = Path(run_dir) / s / "checkpoints"
        if ckpts.is_dir() and any(p.name.isdigit() for p in ckpts.iterdir()):
            return s
    raise InputError(f"{run_dir}: no checkpoint of stage {' or '.join(stages)}")


@dataclass(frozen=True)
class _Sizes:
    """Just the sizes of an env: enough to shape the networks and optimisers."""

    observation_size: int
    action_size: int
    default_params: Any = None
    privileged_size: int = 0  # the critics' privileged inputs (network.critic_privileged)


def restore_learner(
    run_dir: str | Path, stage: str | None = None
) -> tuple[TrainConfig, str, LearnerState, Any, int]:
    """The learner side of a run's newest checkpoint of `stage`.

    The saved state is the flat list of a TrainState's leaves (`jaxiil.agents.checkpoint`),
    whose first ones are the learner's and then the reference actor's. Only those are taken,
    checked against the shapes the run's network config gives (`jax.eval_shape`: nothing is
    computed): the env's and the buffer's leaves that follow may have another layout in a newer
    jaxiil (an env that grew a state field) without touching what fine-tuning needs.

    Returns:
        (the run's config, the stage, LearnerState, reference actor parameters, step).

    Raises:
        InputError: no run, config, network.json or checkpoint, or a checkpoint that does not
            hold the networks of the run's config.
    """
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise InputError(f"run directory {run_dir} does not exist")
    cfg = load_run_config(run_dir)
    stage = pick_stage(run_dir, stage)
    net_path = run_dir / stage / "network.json"
    if not net_path.is_file():
        raise InputError(f"{net_path} is missing: not a jaxiil run directory")
    network = json.loads(net_path.read_text())
    # the shapes only: a grasp guide (which needs the arm env, not its sizes) shapes nothing
    shapes = replace(cfg, guide={"policy": "none"})
    sizes = _Sizes(
        int(network["obs_dim"]),
        int(network["act_dim"]),
        privileged_size=int(network.get("critic_privileged_dim", 0)),  # older runs: none
    )
    ctx = make_context(shapes, sizes, stage)
    key = jax.random.key(0)
    like = jax.eval_shape(lambda: (init_learner(ctx, key), ctx.nets.init_actor(key)))
    leaves, treedef = jax.tree.flatten(like)
    directory = (run_dir / stage / "checkpoints").absolute()
    manager = ocp.CheckpointManager(
        directory,
        options=ocp.CheckpointManagerOptions(create=False, enable_async_checkpointing=False),
    )
    try:
        step = manager.latest_step()
        if step is None:
            raise InputError(f"{directory}: no complete checkpoint")
        saved = manager.restore(step, args=ocp.args.Composite(state=ocp.args.StandardRestore()))
    finally:
        manager.close()
    saved = saved["state"]
    prefix = []
    for i, want in enumerate(leaves):
        got = saved.get(f"leaf{i:05d}")
        if got is None or got.shape != want.shape or got.dtype != want.dtype:
            raise InputError(
                f"{directory}: checkpoint leaf {i} is {None if got is None else got.shape}, the "
                f"run's network config needs {want.shape} {want.dtype}: not this run's networks"
            )
        prefix.append(jax.numpy.asarray(got))
    learner, reference = jax.tree.unflatten(treedef, prefix)
    return cfg, stage, learner, reference, int(step)


def finetune_config(
    cfg: TrainConfig,
    env: dict[str, Any],
    loop: dict[str, Any],
    anchor: dict[str, Any] | None = None,
) -> TrainConfig:
    """The run's config with another env section and loop keys overridden (validated).

    The network, SAC and IIL sections are the run's: the architecture is unchanged. A grasp
    guide (`guide` section) is dropped: it reads the simulator's privileged state, which the
    real arm (and the reality model standing in for it) does not offer. `anchor` is the
    `finetune` section (default: none, the paper's plain fine-tuning); an unknown or bad key
    raises InputError naming it (`finetune.<key>`).
    """
    allowed = {
        "num_envs", "steps_per_iter", "updates_per_iter", "warmup_iters", "eval_every",
        "eval_envs", "eval_steps", "checkpoint_every", "keep_checkpoints", "progress",
    }  # fmt: skip
    bad = sorted(set(loop) - allowed - {"iters"})
    if bad:
        raise InputError(f"fine-tuning: loop.{bad[0]} cannot be set; allowed: {sorted(allowed)}")
    loop = dict(loop)
    iters = int(loop.pop("iters", 10))
    # the stage that continues is named by the checkpoint; both iteration counts are set so
    # whichever it is runs `iters` iterations
    loop.update(exploration_iters=iters, iil_iters=iters)
    # the section is set whole, not merged into the run's (a training run has the default)
    section = config_to_dict(TrainConfig().finetune) | dict(anchor or {})
    return replace(cfg, env=env, loop=loop, guide={"policy": "none"}, finetune=section)


def finetune(
    run_dir: str | Path,
    out_dir: str | Path,
    env_section: dict[str, Any],
    loop: dict[str, Any],
    stage: str | None = None,
    env: Any = None,
    resume: bool = False,
    progress: bool | None = None,
    anchor: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Continue a run's training in another env (normally the mapped reality model).

    Args:
        run_dir: a `jaxiil train` run directory.
        out_dir: where the fine-tuning run goes (config.json, source.json, finetune/).
        env_section: the config's `env` mapping for the new env (recorded, and used to build
            the env unless `env` is given).
        loop: loop keys to override, plus `iters` (fine-tuning iterations, warm-up included).
        stage: the run's stage to continue (default: iil if trained, else exploration).
        env: an env object to use instead of building `env_section` (tests, stand-ins).
        anchor: the `finetune` section: `anchor_weight` (0, the default: no anchor) and
            `anchor_phases` ("grasp" or "all").

    Returns:
        run_stage's result plus "config", "source" and "initial_learner" (whose actor is the
        anchor of an anchored fine-tuning).

    Raises:
        InputError: as `restore_learner`; a bad loop or anchor key; an env of other sizes;
            checkpoints in `out_dir` without `resume`, or of a fine-tuning with another anchor.
    """
    src_cfg, stage, learner, reference, step = restore_learner(run_dir, stage)
    cfg = finetune_config(src_cfg, env_section, loop, anchor)
    if env is None:
        env = make_env(cfg.env.name, cfg.env.kwargs)
    network = json.loads((Path(run_dir) / stage / "network.json").read_text())
    sizes = (env.observation_size, env.action_size)
    if sizes != (network["obs_dim"], network["act_dim"]):
        raise InputError(
            f"fine-tuning: the env's observation and action sizes {sizes} differ from the run's "
            f"networks ({network['obs_dim']}, {network['act_dim']})"
        )
    out_dir = Path(out_dir)
    stage_dir = out_dir / FINETUNE_STAGE_DIR
    ckpts = stage_dir / "checkpoints"
    started = ckpts.is_dir() and any(p.name.isdigit() for p in ckpts.iterdir())
    if not resume and started:
        raise InputError(f"{stage_dir} already holds checkpoints: pass --resume or another --out")
    if started:
        _check_same_anchor(out_dir / "config.json", cfg)
    out_dir.mkdir(parents=True, exist_ok=True)
    checkpoint.write_json_atomic(out_dir / "config.json", config_to_dict(cfg))
    source = {"run": str(run_dir), "stage": stage, "step": step}
    checkpoint.write_json_atomic(out_dir / "source.json", source)
    result = program.run_stage(
        cfg, env, stage, stage_dir, resume, reference, progress,
        initial_learner=learner, warmup_mode="sample",
        # the anchor is the starting actor itself: its own arrays, frozen (never updated)
        anchor_params=learner.actor_params if cfg.uses_anchor else None,
    )  # fmt: skip
    return {**result, "config": cfg, "source": source, "initial_learner": learner}


def _check_same_anchor(config_path: Path, cfg: TrainConfig) -> None:
    """Refuse to resume a fine-tuning under another `finetune` section: the anchor's weight
    is part of what was trained, and with and without an anchor the checkpoints hold other
    leaves (the anchor actor and its carries), which would not restore."""
    if not config_path.is_file():
        return
    old = json.loads(config_path.read_text()).get("finetune") or {}
    old = config_to_dict(TrainConfig().finetune) | old  # a run from before the section
    new = config_to_dict(cfg.finetune)
    changed = sorted(k for k in set(old) | set(new) if old.get(k) != new.get(k))
    if changed:
        what = ", ".join(f"finetune.{k} {old.get(k)!r} -> {new.get(k)!r}" for k in changed)
        raise InputError(
            f"{config_path.parent} was fine-tuned with another anchor ({what}): use another "
            "--out, or the same anchor to resume"
        )
