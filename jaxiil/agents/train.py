"""The compiled training loop: `collect`, `sgd_step`, `train_step`, composed by `iterate`.

One iteration (`train_step`, one jitted call) collects `steps_per_iter` control steps from
`num_envs` vmapped envs with `lax.scan`, writes one sequence per env into the replay buffer and
runs `updates_per_iter` gradient updates in a second `lax.scan`; no Python runs per env step.
The first `warmup_iters` iterations (`warmup_step`) act uniformly at random and do not update.
The program runs both kinds through `iterate`, one compiled program (the env, by far the
longest part of a compile, appears in it once), and one evaluation shared by the stages.

Stages: "exploration" trains the reference policy with SAC on info["reward_exploration"];
"iil" trains the IIP on info["reward_grasp"] with the IIL objective, the reference frozen.
The orchestration (checkpoints, logs, evaluation, stages) lives in `jaxiil.agents.program`.
"""

from __future__ import annotations

import dataclasses
import inspect
import json
from dataclasses import dataclass
from functools import partial
from typing import Any

import jax
import jax.numpy as jnp
import optax
from flax import struct

from jaxiil.agents import (
    distributions,
    iil,
    lr_schedule,
    moving_average,
    phase_gate,
    phase_reading,
    replay,
)
from jaxiil.agents.config import GuideConfig, IILConfig, LoopConfig, TrainConfig, config_to_dict
from jaxiil.agents.guide import Guide, make_guide
from jaxiil.agents.losses import Metrics, make_batch, make_losses
from jaxiil.agents.networks import Networks, RecurrentState, reset_carry
from jaxiil.agents.replay import SequenceBuffer, Transition
from jaxiil.errors import InputError
from jaxiil.xla_options import fast_jit

STAGES = ("exploration", "iil")


@struct.dataclass
class LearnerState:
    """Everything the gradient updates change.

    Attributes:
        actor_params, critic_params, target_critic_params: network parameters (critics stacked 2).
        log_alpha: () log of the entropy temperature.
        actor_opt, critic_opt, alpha_opt: optax states.
        updates: () int32 number of gradient updates done in this stage.
    """

    actor_params: Any
    critic_params: Any
    target_critic_params: Any
    log_alpha: jax.Array
    actor_opt: Any
    critic_opt: Any
    alpha_opt: Any
    updates: jax.Array


@struct.dataclass
class EpisodeStats:
    """Sums over the episodes that ended in a stretch of collection (all () float32)."""

    episodes: jax.Array
    return_sum: jax.Array
    success: jax.Array
    encounter: jax.Array
    coverage: jax.Array
    length: jax.Array
    blowups: jax.Array  # env steps (not episodes) whose simulation blew up and was reset
    nan_actions: jax.Array  # non-finite action entries the envs replaced by zero
    # the episodes of the envs a grasp guide teaches (left out of the sums above)
    guide_episodes: jax.Array
    guide_success: jax.Array

    @staticmethod
    def zero() -> EpisodeStats:
        z = jnp.zeros((), jnp.float32)
        return EpisodeStats(z, z, z, z, z, z, z, z, z, z)

    def __add__(self, other: EpisodeStats) -> EpisodeStats:
        return jax.tree.map(jnp.add, self, other)


@struct.dataclass
class CollectorState:
    """The running envs and everything needed to continue them.

    Attributes:
        env_state: env states, leaves (N, ...).
        obs: (N, obs_dim) current observations.
        reset: (N,) bool, true where `obs` starts an episode.
        carry: RecurrentState entering the next step, leaves (N, ...).
        tail: the last burn_in transitions, leaves (N, burn_in, ...): the next sequence's prefix.
        tail_state: RecurrentState entering `tail`'s first step, leaves (N, ...).
        episode_return: (N,) running return of the stage's reward.
        episode_length: (N,) running episode length.
        guide_memory: a grasp guide's memory of each env's episode, leaves (N, ...) (None
            without a guide).
    """

    env_state: Any
    obs: jax.Array
    reset: jax.Array
    carry: RecurrentState
    tail: Transition
    tail_state: RecurrentState
    episode_return: jax.Array
    episode_length: jax.Array
    guide_memory: Any = None


@struct.dataclass
class TrainState:
    """The whole state of a stage: restoring it continues the run bit for bit.

    Attributes:
        learner: parameters and optimiser states.
        reference_params: frozen exploration-policy actor parameters (a copy of the actor's in
            the exploration stage and in an iil stage without reference, unused there).
        buffer: the sequence replay buffer.
        collector: the running envs.
        key: PRNG key.
        iteration: () int32 iterations done in this stage.
        env_steps: () int32 env steps collected in this stage (all envs).
        anchor_params: the frozen starting actor of an anchored fine-tuning
            (`finetune.anchor_weight`); None (no leaves: the checkpoint layout of every other
            run is unchanged) without.
        actor_average: the exponential moving average of the actor's weights
            (`sac.actor_average_decay`, `jaxiil.agents.moving_average`); None without. Its
            leaves come last, so a checkpoint without it keeps its layout.
    """

    learner: LearnerState
    reference_params: Any
    buffer: SequenceBuffer
    collector: CollectorState
    key: jax.Array
    iteration: jax.Array
    env_steps: jax.Array
    anchor_params: Any = None
    actor_average: Any = None


def _averaged(ctx: Context, state: TrainState, n_updates: Any) -> TrainState:
    """`state` with its actor average moved toward the actor after `n_updates` updates."""
    if state.actor_average is None:
        return state
    average = moving_average.update(
        state.actor_average, state.learner.actor_params, ctx.cfg.sac.actor_average_decay, n_updates
    )
    return state.replace(actor_average=average)


@dataclass(frozen=True, eq=False)
class Context:
    """The static side of a stage, closed over by the jitted functions (never traced)."""

    cfg: TrainConfig
    stage: str
    nets: Networks
    env: Any
    env_params: Any
    losses: tuple
    actor_tx: optax.GradientTransformation
    critic_tx: optax.GradientTransformation
    alpha_tx: optax.GradientTransformation
    guide: Guide | None = None

    @property
    def uses_reference(self) -> bool:
        """Whether the frozen exploration policy runs in this stage (collection and losses):
        only in the iil stage of a config that uses it (`TrainConfig.uses_reference`)."""
        return self.stage == "iil" and self.cfg.uses_reference

    @property
    def uses_anchor(self) -> bool:
        """Whether a fine-tuning anchor actor runs beside the actor (`TrainConfig.uses_anchor`)."""
        return self.cfg.uses_anchor

    @property
    def reads_phase(self) -> bool:
        """Whether the actor carries and trains a phase head (`iil.phase_reading_weight`): in
        the iil stage only, so a reference trained without one stays as it was."""
        return self.stage == "iil" and self.cfg.reads_phase

    @property
    def gates_phase(self) -> bool:
        """Whether the actor has a grasp head gated by its phase reading (`iil.phase_gate`): in
        the iil stage only, like the phase head it needs."""
        return self.stage == "iil" and self.cfg.gates_phase


def make_context(cfg: TrainConfig, env: Any, stage: str) -> Context:
    """Networks, losses and optimisers of one stage for an env."""
    if stage not in STAGES:
        raise ValueError(f"unknown stage {stage!r}")
    nets = Networks(
        int(env.observation_size),
        int(env.action_size),
        cfg.network,
        privileged_size(cfg, env),
        anchored=cfg.uses_anchor,
    )

    def tx(lr: float) -> optax.GradientTransformation:
        return optax.chain(optax.clip_by_global_norm(cfg.sac.max_grad_norm), optax.adam(lr))

    return Context(
        cfg=cfg,
        stage=stage,
        nets=nets,
        env=env,
        env_params=env.default_params,
        losses=make_losses(nets, cfg, stage),
        actor_tx=tx(cfg.sac.actor_lr),
        critic_tx=tx(cfg.sac.critic_lr),
        alpha_tx=optax.adam(cfg.sac.alpha_lr),
        # the grasp guide teaches the iil stage only (the reference's stage learns no grasp)
        guide=make_guide(cfg.guide, env, cfg.loop.num_envs) if stage == "iil" else None,
    )


def privileged_size(cfg: TrainConfig, env: Any) -> int:
    """How many privileged features the critics take (`network.critic_privileged`), 0 without."""
    if not cfg.network.critic_privileged:
        return 0
    size = getattr(env, "privileged_size", None)
    if not size:
        raise InputError(
            "network.critic_privileged: the env reports no privileged state "
            f"({type(env).__name__} has no privileged_size; the blind_grasp arm env has)"
        )
    return int(size)


def _stage_reward(ctx: Context, info: dict[str, jax.Array]) -> jax.Array:
    return info["reward_exploration"] if ctx.stage == "exploration" else info["reward_grasp"]


def policy_step(
    ctx: Context,
    learner: LearnerState,
    reference_params: Any,
    carry: RecurrentState,
    obs: jax.Array,
    reset: jax.Array,
    key: jax.Array,
    mode: str,
    random_actions: jax.Array | None = None,
    anchor_params: Any = None,
):
    """One control step of the policy for a batch of envs.

    Args:
        carry: RecurrentState entering this step (leaves (N, ...)), before the episode reset.
        obs: (N, obs_dim); reset: (N,) bool, true at episode starts.
        mode: "sample" (training), "random" (warm-up: uniform actions) or "deterministic"
            (evaluation: tanh(mean)).
        random_actions: () bool, only with mode "sample": where true, the uniform actions of
            mode "random" (from the same key) instead, so that one compiled program serves
            warm-up and training.
        anchor_params: the fine-tuning anchor's actor (`ctx.uses_anchor`, not in mode
            "deterministic"): its carry is stored with each sequence, as the reference's.

    Returns:
        the RecurrentState after the step (prev_action = this action) and the action (N, act_dim).
    """
    nets = ctx.nets
    prev = jnp.where(reset[:, None], 0.0, carry.prev_action)
    x = nets.policy_input(obs, prev)
    actor_carry, (mean, log_std) = nets.actor_step(
        learner.actor_params, reset_carry(carry.actor, reset), x
    )
    critic_carry, reference_carry, anchor_carry = carry.critic, carry.reference, carry.anchor
    if mode != "deterministic":
        # the critics' and the reference's states are stored with each sequence as its start
        critic_carry, _ = nets.critic_encode(
            learner.critic_params, reset_carry(carry.critic, reset), x
        )
        if ctx.uses_reference:
            reference_carry, _ = nets.actor_step(
                reference_params, reset_carry(carry.reference, reset), x
            )
        if ctx.uses_anchor:
            if anchor_params is None:
                raise ValueError("policy_step: a fine-tuning anchor needs its actor's parameters")
            anchor_carry, _ = nets.actor_step(anchor_params, reset_carry(carry.anchor, reset), x)
    if mode == "sample":
        action, _ = distributions.sample(key, mean, log_std)
        if random_actions is not None:
            uniform = jax.random.uniform(key, mean.shape, minval=-1.0, maxval=1.0)
            action = jnp.where(random_actions, uniform, action)
    elif mode == "random":
        action = jax.random.uniform(key, mean.shape, minval=-1.0, maxval=1.0)
    elif mode == "deterministic":
        action = distributions.mode(mean)
    else:
        raise ValueError(f"unknown mode {mode!r}")
    new = RecurrentState(actor_carry, critic_carry, reference_carry, action, anchor_carry)
    return new, action


# False: always jax.vmap(env.step), even for an env with a batched step (benchmarks compare)
USE_STEP_BATCH = True


def _defined_by(cls: type, name: str) -> type | None:
    return next((c for c in cls.__mro__ if name in vars(c)), None)


def step_envs(env: Any, kernel: str = "auto"):
    """`step` over a batch of envs with shared params: the env's own `step_batch` where it has
    one (the arm's: the rod in its fast batch-minor layout, the same physics to round-off),
    else `jax.vmap(env.step)`. Both take and return a leading env axis.

    `kernel` (`loop.env_kernel`) is passed to a `step_batch` that takes one (`env_kernel`).

    `step_batch` counts only where the class that defines `step` defines it too: a wrapper
    that forwards unknown attributes to an inner env (an observation mapper, the reality
    model) must not have its own `step` bypassed by the inner env's batched one.
    """
    cls = type(env)
    owner = _defined_by(cls, "step_batch")
    if USE_STEP_BATCH and owner is not None and owner is _defined_by(cls, "step"):
        kernel = env_kernel(env, kernel)
        return env.step_batch if kernel is None else partial(env.step_batch, kernel=kernel)
    return jax.vmap(env.step, in_axes=(0, 0, 0, None))


def env_kernel(env: Any, kernel: str = "auto") -> str | None:
    """The kernel `step_envs` asks of the env's `step_batch` (None: it takes no such choice).

    `kernel` ("auto", "xla" or "native"), with "auto" resolved to "xla" when JAX has several
    devices: the state may then be sharded over them (loop.shard_envs), which XLA partitions
    and a custom call not. The env resolves the rest ("auto": native where it builds).
    """
    step_batch = getattr(env, "step_batch", None)
    if step_batch is None or "kernel" not in inspect.signature(step_batch).parameters:
        return None
    if kernel == "auto" and len(jax.devices()) > 1:
        return "xla"
    return kernel


def collect(
    ctx: Context,
    learner: LearnerState,
    reference_params: Any,
    collector: CollectorState,
    key: jax.Array,
    num_steps: int,
    mode: str = "sample",
    random_actions: jax.Array | None = None,
    anchor_params: Any = None,
):
    """Run `num_steps` control steps in every env (lax.scan over steps, vmap over envs).

    Args:
        mode, random_actions, anchor_params: as in `policy_step`.

    Returns:
        the collector after the steps, the transitions (leaves (num_steps, N, ...), time-major)
        and the EpisodeStats of the episodes that ended.
    """
    step_keys = jax.random.split(key, num_steps)
    col, transitions, (stats, _), _ = _rollout(
        ctx, learner, reference_params, collector, step_keys, num_steps, mode, random_actions,
        anchor_params,
    )  # fmt: skip
    return col, transitions, stats


def _rollout(
    ctx: Context,
    learner: LearnerState,
    reference_params: Any,
    collector: CollectorState,
    step_keys: jax.Array,
    mark: int,
    mode: str,
    random_actions: jax.Array | None,
    anchor_params: Any = None,
):
    """The scan of `collect` over one key a step, marking step `mark` (0 <= mark <= steps).

    Returns:
        the collector after the steps; the transitions (leaves (steps, N, ...)); the
        EpisodeStats of the steps before `mark` and of those from it, summed apart (in the
        order two separate collections sum them); and the recurrent state after the first
        `mark` steps.
    """
    env, params = ctx.env, ctx.env_params
    n = collector.obs.shape[0]

    def body(carry, inp):
        col, before, after = carry
        i, step_key = inp
        k_act, k_env = jax.random.split(step_key)
        new_carry, action = policy_step(
            ctx, learner, reference_params, col.carry, col.obs, col.reset, k_act, mode,
            random_actions, anchor_params,
        )  # fmt: skip
        f = lambda b: b.astype(jnp.float32)  # noqa: E731
        guide_leaves, own = {}, jnp.ones((n,), jnp.float32)
        if ctx.guide is not None and mode != "deterministic":
            g = ctx.guide.apply(
                col.env_state, action, col.guide_memory, col.carry.prev_action, col.reset
            )
            action = g.actions
            col = col.replace(guide_memory=g.memory)
            new_carry = new_carry.replace(prev_action=action)
            own = 1.0 - f(g.taught)
            guide_leaves = dict(
                guided=f(g.guided),
                teacher_action=g.teacher_action,
                teacher_active=f(g.teacher_active),
            )
        env_keys = jax.random.split(k_env, n)
        obs, env_state, _, terminated, truncated, info = step_envs(env, ctx.cfg.loop.env_kernel)(
            env_keys, col.env_state, action, params
        )
        done = terminated | truncated
        transition = Transition(
            obs=col.obs,
            next_obs=info["terminal_obs"],
            action=action,
            reward_exploration=info["reward_exploration"],
            reward_grasp=info["reward_grasp"],
            terminated=f(terminated),
            done=f(done),
            reset=col.reset,
            phase=info["phase"].astype(jnp.int32),
            valid=jnp.ones((n,), jnp.float32),
            **guide_leaves,
            **(
                dict(privileged=info["privileged"], next_privileged=info["next_privileged"])
                if ctx.nets.privileged_dim
                else {}
            ),
        )
        ret = col.episode_return + _stage_reward(ctx, info)
        length = col.episode_length + 1
        # the episodes of the envs a guide teaches are not the policy's: left out of the stats
        d = f(done) * own
        step_stats = EpisodeStats(
            episodes=d.sum(),
            return_sum=(d * ret).sum(),
            success=(d * f(info["success"])).sum(),
            encounter=(d * f(info["encounter"])).sum(),
            coverage=(d * info["coverage"].astype(jnp.float32)).sum(),
            length=(d * length).sum(),
            blowups=f(info["blowup"]).sum(),
            nan_actions=info["nan_action"].astype(jnp.float32).sum(),
            guide_episodes=(f(done) * (1.0 - own)).sum(),
            guide_success=(f(done) * (1.0 - own) * f(info["success"])).sum(),
        )
        # selects, not adds of zero: each part's sum is the one its own collection makes
        pick = lambda c, a, b: jax.tree.map(lambda x, y: jnp.where(c, x, y), a, b)  # noqa: E731
        before = pick(i < mark, before + step_stats, before)
        after = pick(i >= mark, after + step_stats, after)
        col = col.replace(
            env_state=env_state,
            obs=obs,
            reset=done,
            carry=new_carry,
            episode_return=jnp.where(done, 0.0, ret),
            episode_length=jnp.where(done, 0.0, length),
        )
        return (col, before, after), (transition, new_carry)

    steps = step_keys.shape[0]
    init = (collector, EpisodeStats.zero(), EpisodeStats.zero())
    (final, before, after), (transitions, carries) = jax.lax.scan(
        body, init, (jnp.arange(steps), step_keys)
    )
    mid = collector.carry if mark == 0 else jax.tree.map(lambda x: x[mark - 1], carries)
    return final, transitions, (before, after), mid


def collect_sequences(
    ctx: Context,
    state: TrainState,
    key: jax.Array,
    mode: str,
    random_actions: jax.Array | None = None,
):
    """Collect one iteration and cut it into one stored sequence per env.

    A sequence is the previous tail (burn_in steps) followed by the T new steps; its start state
    is the carry that entered the tail. The new tail is the last burn_in new steps, entered by the
    carry after the first T - burn_in new steps.

    The T steps run in one scan (one copy of the env in the compiled program), with the keys
    and the sums of the two collections (T - burn_in steps, then burn_in) that earlier
    versions ran: the same run up to rounding (the critics' recurrent states come out of the
    differently fused loop up to one unit in the last place; the actor, env and learner
    agreed bit for bit over a short run).
    """
    burn, steps = ctx.cfg.replay.burn_in, ctx.cfg.loop.steps_per_iter
    k1, k2 = jax.random.split(key)
    step_keys = jax.random.split(k1, steps - burn)
    if burn:
        step_keys = jnp.concatenate([step_keys, jax.random.split(k2, burn)])
    old = state.collector
    col, new, (stats, stats2), mid_state = _rollout(
        ctx, state.learner, state.reference_params, old, step_keys, steps - burn, mode,
        random_actions, state.anchor_params,
    )  # fmt: skip
    new = jax.tree.map(lambda x: jnp.swapaxes(x, 0, 1), new)  # (N, T, ...)
    if burn:
        stats = stats + stats2
        col = col.replace(tail=jax.tree.map(lambda x: x[:, steps - burn :], new))
    col = col.replace(tail_state=mid_state)
    sequences = jax.tree.map(lambda a, b: jnp.concatenate([a, b], axis=1), old.tail, new)
    buffer = replay.add(state.buffer, sequences, old.tail_state)
    n = old.obs.shape[0]
    return state.replace(collector=col, buffer=buffer, env_steps=state.env_steps + n * steps), stats


def sgd_step(
    ctx: Context,
    learner: LearnerState,
    reference_params: Any,
    batch,
    key: jax.Array,
    anchor_params: Any = None,
    env_steps: jax.Array | None = None,
):
    """One gradient update of critics, actor and temperature on a batch; then the targets.

    `anchor_params`: the fine-tuning anchor's frozen actor (`ctx.uses_anchor`), else None.
    `env_steps`: () int, the stage's env steps so far, for a schedule counted in env steps
    (the iil share's, the learning rates' `sac.lr_decay`, the grasp term's `iil.grasp_decay`).

    The three losses share one no-gradient pass (`prepare`) with the parameters before the
    update; the actor loss therefore sees the critics before their update (as in Brax's SAC).

    Returns:
        the updated LearnerState and the update's metrics (scalars).
    """
    if ctx.cfg.sac.lr_decay != "none" and env_steps is None:
        raise ValueError("sac.lr_decay is set: sgd_step needs env_steps")
    # the grasp term's late fall is the iil stage's, like the rest of Eq. 1's weights; the
    # temperature slows with that term, and stops where it weighs nothing (iil.temperature_scale)
    grasp_decays = ctx.stage == "iil" and ctx.cfg.iil.grasp_decay != "none"
    w_grasp = iil.grasp_weight(ctx.cfg.iil, env_steps) if grasp_decays else None
    scales_alpha = grasp_decays or (ctx.stage == "iil" and ctx.cfg.iil.grasp_weight == 0)
    prepare, critic_loss, actor_loss, alpha_loss = ctx.losses
    k_mask, k_critic, k_actor = jax.random.split(key, 3)
    if ctx.stage == "iil":
        share = iil.exploration_share(ctx.cfg.iil, learner.updates, env_steps)
    else:  # no reference yet: no transition goes to Eq. 2, and the iil section plays no part
        share = jnp.zeros((), jnp.float32)
    masks = iil.assign(k_mask, batch.phase, batch.valid, share, ctx.stage == "iil")
    pre = prepare(
        learner.actor_params,
        learner.critic_params,
        learner.target_critic_params,
        reference_params,
        batch,
        anchor_params,
    )

    (_, c_metrics), grads = jax.value_and_grad(critic_loss, has_aux=True)(
        learner.critic_params, learner.target_critic_params, pre, learner.log_alpha, batch, k_critic
    )
    upd, critic_opt = ctx.critic_tx.update(grads, learner.critic_opt, learner.critic_params)
    upd = lr_schedule.scale_updates(ctx.cfg.sac, upd, env_steps)
    critic_params = optax.apply_updates(learner.critic_params, upd)

    (_, (a_metrics, logp)), grads = jax.value_and_grad(actor_loss, has_aux=True)(
        learner.actor_params,
        learner.critic_params,
        pre,
        learner.log_alpha,
        batch,
        masks,
        k_actor,
        w_grasp,
    )
    upd, actor_opt = ctx.actor_tx.update(grads, learner.actor_opt, learner.actor_params)
    upd = lr_schedule.scale_updates(ctx.cfg.sac, upd, env_steps)
    actor_params = optax.apply_updates(learner.actor_params, upd)

    (_, t_metrics), grad = jax.value_and_grad(alpha_loss, has_aux=True)(
        learner.log_alpha, logp, masks[1]
    )
    upd, alpha_opt = ctx.alpha_tx.update(grad, learner.alpha_opt, learner.log_alpha)
    if scales_alpha:  # after Adam, whose step would not shrink with a scaled gradient
        upd = upd * iil.temperature_scale(ctx.cfg.iil, env_steps)
    log_alpha = optax.apply_updates(learner.log_alpha, upd)

    target = optax.incremental_update(critic_params, learner.target_critic_params, ctx.cfg.sac.tau)
    pre_contact = batch.valid * (batch.phase == 0)
    metrics = {
        **c_metrics,
        **a_metrics,
        **t_metrics,
        "exploration_share": share,
        **({} if w_grasp is None else {"grasp_weight": w_grasp}),
        "exploration_assigned": masks[0].sum() / jnp.maximum(pre_contact.sum(), 1.0),
    }
    learner = LearnerState(
        actor_params,
        critic_params,
        target,
        log_alpha,
        actor_opt,
        critic_opt,
        alpha_opt,
        learner.updates + 1,
    )
    return learner, metrics


def _episode_metrics(stats: EpisodeStats, guide: bool = False) -> Metrics:
    """Per-episode means of the policy's episodes (NaN where none ended); with `guide`, also
    the number and success rate of the episodes of the envs the guide teaches."""
    n = jnp.maximum(stats.episodes, 1.0)
    nan_if_none = lambda x: jnp.where(stats.episodes > 0, x / n, jnp.nan)  # noqa: E731
    extra = {}
    if guide:
        g = stats.guide_episodes
        extra = {
            "guide_episodes": g,
            "guide_success": jnp.where(g > 0, stats.guide_success / jnp.maximum(g, 1.0), jnp.nan),
        }
    return extra | {
        "episodes": stats.episodes,
        "return": nan_if_none(stats.return_sum),
        "success": nan_if_none(stats.success),
        "encounter": nan_if_none(stats.encounter),
        "coverage": nan_if_none(stats.coverage),
        "episode_length": nan_if_none(stats.length),
        "blowups": stats.blowups,
        "nan_actions": stats.nan_actions,
    }


def update_many(ctx: Context, state: TrainState, key: jax.Array) -> tuple[LearnerState, Metrics]:
    """`updates_per_iter` sgd steps (lax.scan), each on a fresh batch sampled from the buffer.

    Returns:
        the new LearnerState and the metrics averaged over the updates.
    """
    cfg = ctx.cfg

    def update(learner, k):
        k_sample, k_sgd = jax.random.split(k)
        seq, start = replay.sample(state.buffer, k_sample, cfg.sac.batch_size)
        batch = make_batch(ctx.nets, cfg, ctx.stage, seq, start)
        return sgd_step(
            ctx,
            learner,
            state.reference_params,
            batch,
            k_sgd,
            state.anchor_params,
            state.env_steps,
        )

    learner, metrics = jax.lax.scan(
        update, state.learner, jax.random.split(key, cfg.loop.updates_per_iter)
    )
    return learner, jax.tree.map(jnp.mean, metrics)


def train_step(ctx: Context, state: TrainState) -> tuple[TrainState, Metrics]:
    """One iteration: collect, store, `updates_per_iter` sgd steps (all inside one jit).

    The program runs `iterate`, which does the same (bit for bit) and serves warm-up too.
    """
    key, k_collect, k_update = jax.random.split(state.key, 3)
    state, stats = collect_sequences(ctx, state, k_collect, "sample")
    learner, metrics = update_many(ctx, state, k_update)
    state = state.replace(learner=learner, key=key, iteration=state.iteration + 1)
    state = _averaged(ctx, state, ctx.cfg.loop.updates_per_iter)
    return state, {**metrics, **_episode_metrics(stats, ctx.guide is not None)}


def warmup_step(
    ctx: Context, state: TrainState, mode: str = "random"
) -> tuple[TrainState, Metrics]:
    """One warm-up iteration: uniform random actions (or, with mode "sample", the policy's
    sampled actions, as fine-tuning a trained policy does), stored; no update."""
    key, k_collect = jax.random.split(state.key)
    state, stats = collect_sequences(ctx, state, k_collect, mode)
    state = state.replace(key=key, iteration=state.iteration + 1)
    return state, _episode_metrics(stats, ctx.guide is not None)


def iterate(
    ctx: Context, state: TrainState, random_actions: jax.Array, learn: jax.Array
) -> tuple[TrainState, Metrics]:
    """Any iteration in one program: `train_step` where `learn`, else `warmup_step`.

    Compiling warm-up and training apart put the env (by far the longest part of the compile)
    into two programs; here it is in one, and the updates sit in a `lax.cond`.

    Args:
        random_actions: () bool: uniform actions (warm-up) instead of the policy's samples.
        learn: () bool: run the `updates_per_iter` updates (false in warm-up).

    Returns:
        what `train_step` (learn) or `warmup_step` (not learn; mode "random" where
        random_actions, else "sample") return, bit for bit, the update metrics NaN where
        nothing was learned.
    """
    # the keys of train_step (three) or of warmup_step (two), so that either run is unchanged
    k3, k2 = jax.random.split(state.key, 3), jax.random.split(state.key, 2)
    impl = jax.random.key_impl(state.key)
    pick = lambda a, b: jax.random.wrap_key_data(  # noqa: E731
        jnp.where(learn, jax.random.key_data(a), jax.random.key_data(b)), impl=impl
    )
    key, k_collect, k_update = pick(k3[0], k2[0]), pick(k3[1], k2[1]), k3[2]
    state, stats = collect_sequences(ctx, state, k_collect, "sample", random_actions)

    def no_update(state, _):
        shapes = jax.eval_shape(partial(update_many, ctx), state, k_update)[1]
        return state.learner, jax.tree.map(lambda s: jnp.full(s.shape, jnp.nan, s.dtype), shapes)

    learner, metrics = jax.lax.cond(learn, partial(update_many, ctx), no_update, state, k_update)
    state = state.replace(learner=learner, key=key, iteration=state.iteration + 1)
    state = _averaged(ctx, state, jnp.where(learn, ctx.cfg.loop.updates_per_iter, 0))
    return state, {**metrics, **_episode_metrics(stats, ctx.guide is not None)}


def _reset_envs(ctx: Context, key: jax.Array, n: int):
    return jax.vmap(ctx.env.reset, in_axes=(0, None))(jax.random.split(key, n), ctx.env_params)


def init_collector(ctx: Context, key: jax.Array, n: int) -> CollectorState:
    """Fresh envs, zero recurrent states and a padding tail (invalid, episode starts)."""
    obs, env_state = _reset_envs(ctx, key, n)
    nets = ctx.nets
    zero = nets.zero_state((n,))
    return CollectorState(
        env_state=env_state,
        obs=obs,
        reset=jnp.ones((n,), bool),
        carry=zero,
        tail=replay.empty_transitions(
            (n, ctx.cfg.replay.burn_in),
            nets.obs_dim,
            nets.act_dim,
            ctx.guide is not None,
            nets.privileged_dim,
        ),
        tail_state=zero,
        episode_return=jnp.zeros((n,)),
        episode_length=jnp.zeros((n,)),
        guide_memory=None if ctx.guide is None else ctx.guide.initial_memory(n),
    )


def init_learner(ctx: Context, key: jax.Array, actor_params: Any = None) -> LearnerState:
    """New parameters (or the given actor's), targets equal to the critics, fresh optimisers."""
    k_actor, k_critic = jax.random.split(key)
    nets = ctx.nets
    if actor_params is None:
        actor_params = nets.init_actor(k_actor)
    if ctx.reads_phase:  # a fresh head, also on an actor started from the reference's weights
        k_head = jax.random.fold_in(k_actor, 1)
        actor_params = phase_reading.attach(actor_params, k_head, nets.cfg.gru_sizes[-1])
    if ctx.gates_phase:  # the grasp head starts as a copy of the actor's own MLP head
        actor_params = phase_gate.attach(actor_params, len(nets.cfg.mlp_hidden))
    critic_params = nets.init_critics(k_critic)
    log_alpha = jnp.log(jnp.asarray(ctx.cfg.sac.init_alpha, jnp.float32))
    return LearnerState(
        actor_params=actor_params,
        critic_params=critic_params,
        target_critic_params=jax.tree.map(jnp.copy, critic_params),
        log_alpha=log_alpha,
        actor_opt=ctx.actor_tx.init(actor_params),
        critic_opt=ctx.critic_tx.init(critic_params),
        alpha_opt=ctx.alpha_tx.init(log_alpha),
        updates=jnp.zeros((), jnp.int32),
    )


def init_state(
    ctx: Context, key: jax.Array, reference_params: Any = None, anchor_params: Any = None
) -> TrainState:
    """The state at iteration 0 of a stage.

    Args:
        reference_params: the frozen exploration actor (required in an "iil" stage that uses
            it, `ctx.uses_reference`; otherwise a copy of the new actor stands in, unused).
        anchor_params: the frozen actor a fine-tuning is anchored to (required exactly when
            `ctx.uses_anchor`).
    """
    if ctx.uses_reference and reference_params is None:
        raise ValueError("the iil stage needs the exploration policy's parameters")
    if ctx.uses_anchor != (anchor_params is not None):
        given = "given" if anchor_params is not None else "none"
        raise ValueError(
            "anchor_params must be given exactly when finetune.anchor_weight > 0 "
            f"(weight {ctx.cfg.finetune.anchor_weight}, anchor {given})"
        )
    k_learn, k_env, k_run = jax.random.split(key, 3)
    init_actor = (
        reference_params if (ctx.stage == "iil" and ctx.cfg.iil.init_from_reference) else None
    )
    learner = init_learner(ctx, k_learn, init_actor)
    if reference_params is None:
        reference_params = learner.actor_params
    n = ctx.cfg.loop.num_envs
    collector = init_collector(ctx, k_env, n)
    nets = ctx.nets
    example = replay.empty_transitions(
        (ctx.cfg.seq_len,), nets.obs_dim, nets.act_dim, ctx.guide is not None, nets.privileged_dim
    )
    buffer = replay.init(example, nets.zero_state(), ctx.cfg.replay.capacity)
    return TrainState(
        learner=learner,
        reference_params=reference_params,
        buffer=buffer,
        collector=collector,
        key=k_run,
        iteration=jnp.zeros((), jnp.int32),
        env_steps=jnp.zeros((), jnp.int32),
        anchor_params=anchor_params,
        actor_average=(
            moving_average.init(learner.actor_params) if ctx.cfg.sac.uses_actor_average else None
        ),
    )


def evaluate_returns(ctx: Context, actor_params: Any, key: jax.Array) -> Metrics:
    """`evaluate`'s episode metrics with the return of either stage's reward, not only the
    context's: "return_exploration" and "return_grasp" in place of "return".

    Only the network, the env and `eval_envs`, `eval_steps` (and `replay.burn_in`, the shape of
    an unused tail) enter it, so both stages of a run share one compiled evaluation.
    """
    cfg = ctx.cfg
    k_env, k_run = jax.random.split(key)
    collector = init_collector(ctx, k_env, cfg.loop.eval_envs)
    learner = LearnerState(actor_params, None, None, None, None, None, None, None)
    _, transitions, stats = collect(
        ctx, learner, None, collector, k_run, cfg.loop.eval_steps, "deterministic"
    )

    # the return of each reward, summed in the order `collect` sums the stage's reward
    def body(carry, tr: Transition):
        ret_e, ret_g, sum_e, sum_g = carry
        ret_e, ret_g = ret_e + tr.reward_exploration, ret_g + tr.reward_grasp
        sum_e, sum_g = sum_e + (tr.done * ret_e).sum(), sum_g + (tr.done * ret_g).sum()
        ended = tr.done > 0
        return (jnp.where(ended, 0.0, ret_e), jnp.where(ended, 0.0, ret_g), sum_e, sum_g), None

    zero_n = jnp.zeros((cfg.loop.eval_envs,))
    zero = jnp.zeros((), jnp.float32)
    (_, _, sum_e, sum_g), _ = jax.lax.scan(body, (zero_n, zero_n, zero, zero), transitions)
    metrics = _episode_metrics(stats)
    del metrics["return"]
    for name, total in (("return_exploration", sum_e), ("return_grasp", sum_g)):
        metrics[name] = _episode_metrics(stats.replace(return_sum=total))["return"]
    return metrics


def stage_return(metrics: Metrics, stage: str) -> Metrics:
    """`evaluate_returns`'s metrics with the stage's return as "return" (`evaluate`'s keys)."""
    out = {k: v for k, v in metrics.items() if not k.startswith("return_")}
    out["return"] = metrics["return_exploration" if stage == "exploration" else "return_grasp"]
    return out


def evaluate(ctx: Context, actor_params: Any, key: jax.Array) -> Metrics:
    """Deterministic policy on `eval_envs` fresh envs for `eval_steps` steps.

    Returns:
        episode metrics over the episodes that ended (success, return of the stage's reward,
        encounter, coverage).
    """
    return stage_return(evaluate_returns(ctx, actor_params, key), ctx.stage)


def jitted(ctx: Context) -> dict[str, Any]:
    """The compiled functions of a stage (each compiled on first use):

    iterate(state, random_actions, learn): any iteration (what the program runs);
    train_step, warmup_step (random actions), policy_warmup_step (the policy's sampled actions):
        the same iterations as separate programs (tests and benchmarks);
    evaluate(actor_params, key): the stage's evaluation, in the program shared by the stages
        (`compiled_evaluation`).
    """
    shared = compiled_evaluation(ctx.cfg, ctx.env)
    return {
        # no buffer donation: init_state shares arrays between fields (zero carries, the
        # reference copy), and XLA refuses to donate one buffer twice
        "iterate": fast_jit(partial(iterate, ctx)),
        "train_step": fast_jit(partial(train_step, ctx)),
        "warmup_step": fast_jit(partial(warmup_step, ctx)),
        "policy_warmup_step": fast_jit(partial(warmup_step, ctx, mode="sample")),
        "evaluate": lambda params, key: stage_return(shared(params, key), ctx.stage),
    }


def train(
    cfg: TrainConfig,
    run_dir: Any,
    stages: tuple[str, ...] | None = None,
    resume: bool = False,
    progress: bool | None = None,
    reference: Any = None,
) -> dict[str, Any]:
    """Run the stages into `run_dir` (see `jaxiil.agents.program.train`, which this calls;
    default stages: `cfg.stages`)."""
    from jaxiil.agents import program  # program imports this module: import it late

    return program.train(cfg, run_dir, stages, resume, progress, reference)


# keys that change nothing inside the jitted functions (the seed enters through the state)
_UNTRACED_LOOP_KEYS = (
    "exploration_iters",
    "iil_iters",
    "eval_every",
    "checkpoint_every",
    "keep_checkpoints",
    "progress",
)
_LOOP_DEFAULTS = LoopConfig()
_COMPILED: dict[Any, tuple[Context, dict[str, Any]]] = {}


def _cache_key(cfg: TrainConfig, env: Any, *rest: Any) -> Any:
    """A hashable key of the traced part of `cfg` with `env`, or None (env not hashable).

    The config enters as canonical JSON: env options may be nested mappings (the arm's
    `arm: {n_elem: 10}`), which a frozen dataclass holds but cannot hash.
    """
    loop = dataclasses.replace(
        cfg.loop, **{k: getattr(_LOOP_DEFAULTS, k) for k in _UNTRACED_LOOP_KEYS}
    )
    traced = config_to_dict(dataclasses.replace(cfg, seed=0, loop=loop))
    key = (json.dumps(traced, sort_keys=True, default=repr), env, *rest)
    try:
        hash(key)
    except TypeError:  # an env that is not hashable: no caching
        return None
    return key


def compiled(cfg: TrainConfig, env: Any, stage: str) -> tuple[Context, dict[str, Any]]:
    """`make_context` and `jitted`, cached per (traced part of the config, env, stage).

    Runs that differ only in seed, length, evaluation or checkpoint cadence reuse the compiled
    functions (a resumed stage, a second seed, the test suite), which saves the compile time.
    """
    if stage == "exploration":  # the exploration stage reads nothing of the iil or guide sections
        cfg_key = dataclasses.replace(cfg, iil=IILConfig(), guide=GuideConfig())
    else:
        cfg_key = cfg
    key = _cache_key(cfg_key, env, stage, USE_STEP_BATCH)
    if key is None:
        ctx = make_context(cfg, env, stage)
        return ctx, jitted(ctx)
    if key not in _COMPILED:
        ctx = make_context(cfg, env, stage)
        _COMPILED[key] = (ctx, jitted(ctx))
    return _COMPILED[key]


_EVALUATIONS: dict[Any, Any] = {}


def compiled_evaluation(cfg: TrainConfig, env: Any) -> Any:
    """The jitted `evaluate_returns(actor_params, key)` for `cfg` and `env`, one for both
    stages: cached per (network, env, eval_envs, eval_steps, burn_in), the config's only parts
    that it reads."""
    part = TrainConfig(
        env=cfg.env,
        network=cfg.network,
        replay=dataclasses.replace(TrainConfig().replay, burn_in=cfg.replay.burn_in),
        loop=dataclasses.replace(
            _LOOP_DEFAULTS,
            eval_envs=cfg.loop.eval_envs,
            eval_steps=cfg.loop.eval_steps,
            env_kernel=cfg.loop.env_kernel,
        ),
    )
    key = _cache_key(part, env, USE_STEP_BATCH)
    if key is not None and key in _EVALUATIONS:
        return _EVALUATIONS[key]
    fn = fast_jit(partial(evaluate_returns, make_context(cfg, env, "exploration")))
    if key is not None:
        _EVALUATIONS[key] = fn
    return fn
