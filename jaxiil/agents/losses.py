"""Recurrent SAC losses and the IIL actor objective (paper Eq. 1-3).

`make_losses(nets, cfg, stage)` returns `prepare` (everything without gradient, in one fused
pass) and pure loss closures, each `(params, ..., batch, key) -> (loss, metrics)`:

- `critic_loss`: twin-Q Bellman regression (Haarnoja et al. 2018) with target critics and the
  entropy-regularised target `r + gamma (1 - terminated) (min_i Q'_i(h'_{t+1}, a') - alpha
  log pi(a'|h'_{t+1}))`.
- `actor_loss`: Eq. 1 with N = 2, `lambda_grasp <m_grasp l_grasp> + lambda_exp <m_exp l_exp>`,
  with `l_grasp = alpha log pi(a|h) - min_i Q_i(h, a)` (Eq. 3), `l_exp = |pi_bar(h) -
  pi_bar_exp(h_exp)|^2 / N_a` (Eq. 2) and `<m l> = sum(m l) / max(sum m, 1)`.
- `alpha_loss`: temperature regression towards the target entropy `-scale * act_dim`.

With a grasp guide (`guide` section, jaxiil.agents.guide; beyond the paper) the actor loss
gains `lambda_imit <m_imit l_imit>`, `l_imit = |pi_bar(h) - a_teacher|^2 / N_a`, with m_imit the
transitions whose action the guide chose (`guide.imitate: guided`) or all those after a contact
(`all`: the IIP's own too, labelled with the teacher's action, DAgger).

With a fine-tuning anchor (`finetune` section, jaxiil.reality.finetune; beyond the paper) the
actor loss gains `lambda_anchor <m_anchor l_anchor>`, `l_anchor = |pi_bar(h) - pi_bar_0(h_0)|^2 /
N_a`, pi_bar_0 the frozen starting actor run along the window from its own stored recurrent
state (as the reference of Eq. 2), m_anchor the valid transitions after the first contact
(`anchor_phases: grasp`) or all valid ones (`all`).

With `iil.phase_reading_weight` > 0 (beyond the paper; jaxiil.agents.phase_reading) the iil
stage's actor loss gains `lambda_phase <valid BCE(w . h_t + b, phase_t)>`: a logistic head on the
actor's last GRU state h_t, trained with the actor (backpropagation through time), predicts the
privileged phase that the actor is never given.

With `network.critic_privileged` (beyond the paper; jaxiil.arm.privileged) every Q head also
takes the true state's features: Q(h_t, s_t, a_t) in the regression and the actor loss, and
Q'(h'_{t+1}, s_{t+1}, a') in the target, s_{t+1} the state after the step (before an auto-reset).

The exploration stage is plain SAC (the actor loss is `l_grasp` alone, weight 1, on the
exploration reward); the frozen reference runs only in an iil stage whose config uses it
(`TrainConfig.uses_reference`: not in the SAC ablations, where no transition goes to Eq. 2).

Every network is unrolled along the sampled window from the window's stored recurrent state:
the first `burn_in` steps under `stop_gradient` (R2D2, in `prepare`), then the trained steps
with backpropagation through time. The actor loss uses the critics from before the update (as
Brax's SAC does), so their encodings come from the same no-gradient pass. The recurrent state
that follows step t on the next observation, `h'_{t+1} = f(x_{t+1}, h_t)`, is one extra cell
step on `next_obs` (= info["terminal_obs"]), so a truncated episode bootstraps from its true
last observation, not from the reset one.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import partial
from typing import Any

import jax
import jax.numpy as jnp
from flax import struct

from jaxiil.agents import distributions, phase_reading
from jaxiil.agents.config import TrainConfig
from jaxiil.agents.networks import Networks, RecurrentState, reset_carry, unroll
from jaxiil.agents.replay import Transition

Metrics = dict[str, jax.Array]


@struct.dataclass
class Batch:
    """A sampled batch of windows, time-major. L = burn_in + T; T = trained steps.

    Attributes:
        xs: (L, B, input_dim) network inputs along the whole window.
        resets: (L, B) bool, episode starts (carries zeroed before the step).
        next_xs: (T, B, input_dim) input on the next observation of the same episode.
        actions: (T, B, act_dim) actions taken.
        rewards: (T, B) the stage's reward, scaled.
        terminated: (T, B) 1 where no bootstrap.
        phase: (T, B) int32 interaction phase.
        valid: (T, B) 1 for real (non-padding) transitions.
        start: RecurrentState entering the window, leaves (B, ...).
        imitate: (T, B) 1 where the imitation term applies (the guide's steps, or every step
            the teacher had an action for; None: the run has no guide).
        teacher_actions: (T, B, act_dim) the teacher's actions (None: no guide).
        privileged, next_privileged: (T, B, P) the critics' privileged features before and
            after each step (None: the critics take none, `network.critic_privileged`).
    """

    xs: jax.Array
    resets: jax.Array
    next_xs: jax.Array
    actions: jax.Array
    rewards: jax.Array
    terminated: jax.Array
    phase: jax.Array
    valid: jax.Array
    start: RecurrentState
    imitate: jax.Array | None = None
    teacher_actions: jax.Array | None = None
    privileged: jax.Array | None = None
    next_privileged: jax.Array | None = None


def make_batch(
    nets: Networks, cfg: TrainConfig, stage: str, seq: Transition, start: RecurrentState
) -> Batch:
    """Build a time-major `Batch` from sampled sequences (leaves (B, L, ...)) and start states."""
    burn = cfg.replay.burn_in
    tm = jax.tree.map(lambda x: jnp.swapaxes(x, 0, 1), seq)  # (L, B, ...)
    if cfg.replay.start_state == "zero":
        start = nets.zero_state(start.prev_action.shape[:1])
    # the previous action of step t: a_{t-1}, the stored one for t = 0, zero at episode starts
    prev = jnp.concatenate([start.prev_action[None], tm.action[:-1]], axis=0)
    prev = jnp.where(tm.reset[..., None], 0.0, prev)
    reward = tm.reward_exploration if stage == "exploration" else tm.reward_grasp
    return Batch(
        xs=nets.policy_input(tm.obs, prev),
        resets=tm.reset,
        next_xs=nets.policy_input(tm.next_obs[burn:], tm.action[burn:]),
        actions=tm.action[burn:],
        rewards=cfg.sac.reward_scale * reward[burn:],
        terminated=tm.terminated[burn:],
        phase=tm.phase[burn:],
        valid=tm.valid[burn:],
        start=start,
        **_imitation(cfg, tm, burn),
        **_privileged(tm, burn),
    )


def _privileged(tm: Transition, burn: int) -> dict[str, jax.Array]:
    """The Batch's privileged features of the trained steps, nothing where none are stored."""
    if tm.privileged is None:
        return {}
    return {"privileged": tm.privileged[burn:], "next_privileged": tm.next_privileged[burn:]}


def _imitation(cfg: TrainConfig, tm: Transition, burn: int) -> dict[str, jax.Array]:
    """The Batch's imitation mask and targets (`guide.imitate`), nothing without a guide."""
    if tm.guided is None:
        return {}
    mask = tm.guided if cfg.guide.imitate == "guided" else tm.teacher_active
    return {"imitate": mask[burn:], "teacher_actions": tm.teacher_action[burn:]}


def masked_mean(err: jax.Array, mask: jax.Array) -> jax.Array:
    """sum(mask * err) / max(sum(mask), 1): masks multiply errors, never branch (Brax style)."""
    return jnp.sum(mask * err) / jnp.maximum(jnp.sum(mask), 1.0)


def unroll_window(step: Callable, params: Any, carry: Any, batch: Batch, burn_in: int):
    """Unroll `step(params, carry, x)` over a window: burn-in without gradient, then trained.

    Returns:
        per-step post-step carries (leaves (T, B, ...)) and outputs of the trained steps.
    """
    if burn_in:
        frozen = jax.lax.stop_gradient(params)
        carry, _, _ = unroll(
            partial(step, frozen), carry, batch.xs[:burn_in], batch.resets[:burn_in]
        )
        carry = jax.lax.stop_gradient(carry)
    _, carries, ys = unroll(
        partial(step, params), carry, batch.xs[burn_in:], batch.resets[burn_in:]
    )
    return carries, ys


@struct.dataclass
class Precomputed:
    """What the losses need without gradient, from one fused pass over the window.

    Computed by `prepare` with the parameters before the update, all under stop_gradient.
    Leaves are (T, B, ...) over the trained steps unless noted.

    Attributes:
        actor_in, critic_in: actor and online-critic carries entering the first trained step
            (after the burn-in), leaves (B, ...).
        next_mean, next_log_std: (T, B, act_dim) the actor on the next observation.
        next_target_feature: (T, B, 2, F) the target critics' encoding of the next observation.
        critic_feature: (T, B, 2, F) the online critics' encoding (for the actor loss).
        reference_mean: (T, B, act_dim) the frozen reference's pre-squash mean (iil stage).
        anchor_mean: (T, B, act_dim) the frozen anchor actor's pre-squash mean (None without
            a fine-tuning anchor, `TrainConfig.uses_anchor`).
    """

    actor_in: Any
    critic_in: Any
    next_mean: jax.Array
    next_log_std: jax.Array
    next_target_feature: jax.Array
    critic_feature: jax.Array
    reference_mean: jax.Array
    anchor_mean: jax.Array | None = None


def action_gap(mean: jax.Array, target_mean: jax.Array) -> jax.Array:
    """|tanh(mean) - tanh(target_mean)|^2 / N_a (..., ): the distance of two deterministic
    actions, Eq. 2's and the fine-tuning anchor's (both compare two actors' pre-squash means)."""
    diff = distributions.mode(mean) - distributions.mode(target_mean)
    return jnp.mean(jnp.square(diff), axis=-1)


def anchor_mask(phase: jax.Array, valid: jax.Array, phases: str) -> jax.Array:
    """The transitions the fine-tuning anchor applies to (float, the shape of `phase`).

    Args:
        phase: (...) int, 0 before the first contact, 1 after.
        valid: (...) 1 for real transitions.
        phases: "grasp" (phase 1 only: the grasp the simulation policy learned to hold) or
            "all" (every valid transition).
    """
    valid = valid.astype(jnp.float32)
    if phases == "grasp":
        return valid * (phase == 1).astype(jnp.float32)
    if phases == "all":
        return valid
    raise ValueError(f"unknown anchor phases {phases!r}")


def make_losses(nets: Networks, cfg: TrainConfig, stage: str) -> tuple[Callable, ...]:
    """The losses of one stage ("exploration" or "iil").

    Returns:
        prepare(actor, critic, target_critic, reference, batch, anchor=None) -> Precomputed
            (`anchor`: the frozen anchor actor's parameters, required with a fine-tuning
            anchor);
        critic_loss(critic, pre, log_alpha, batch, key) -> (loss, metrics);
        actor_loss(actor, critic, pre, log_alpha, batch, masks, key, grasp_weight=None)
            -> (loss, (metrics, logp)) (`grasp_weight`: () Eq. 1's lambda_grasp in force, from
            jaxiil.agents.iil.grasp_weight; None: the config's `iil.grasp_weight`);
        alpha_loss(log_alpha, logp, m_grasp) -> (loss, metrics).
    """
    burn = cfg.replay.burn_in
    gamma = cfg.sac.gamma
    target_entropy = -cfg.sac.target_entropy_scale * nets.act_dim
    # the frozen reference runs only where Eq. 2 can use it (not in the SAC ablations)
    with_reference = stage == "iil" and cfg.uses_reference
    # Eq. 1's weights are the iil stage's: the exploration stage is plain SAC, which keeps
    # the iil section out of it (a run may change that section until its iil stage starts)
    w_exp, w_grasp = (
        (cfg.iil.exploration_weight, cfg.iil.grasp_weight) if stage == "iil" else (0.0, 1.0)
    )
    w_imit = cfg.guide.imitation_weight if (stage == "iil" and cfg.uses_guide) else 0.0
    # the phase head trains in the iil stage only, the one that has it (train.Context.reads_phase)
    w_phase = cfg.iil.phase_reading_weight if stage == "iil" else 0.0
    # the anchor runs in either stage: a fine-tuning continues whichever its checkpoint names
    w_anchor = cfg.finetune.anchor_weight
    with_anchor = cfg.uses_anchor
    if with_anchor and not nets.anchored:
        raise ValueError("finetune.anchor_weight > 0 needs Networks(anchored=True)")

    def prepare(
        actor_params, critic_params, target_params, reference_params, batch: Batch,
        anchor_params=None,
    ):  # fmt: skip
        # one scan runs every network that needs no gradient (the burn-in of the trained ones
        # included): far fewer scans to compile and run than one unroll per network and loss
        if with_anchor and anchor_params is None:
            raise ValueError("prepare: a fine-tuning anchor needs the anchor actor's parameters")
        frozen = jax.lax.stop_gradient(
            (actor_params, critic_params, target_params, reference_params, anchor_params)
        )
        actor_params, critic_params, target_params, reference_params, anchor_params = frozen
        start = batch.start

        def step(carry, inp):
            x, reset = inp
            a, c, t, r, anc = (reset_carry(h, reset) for h in carry)
            a, _ = nets.actor_step(actor_params, a, x)
            c, feature = nets.critic_encode(critic_params, c, x)
            t, _ = nets.critic_encode(target_params, t, x)
            ref_mean = jnp.zeros(x.shape[:-1] + (nets.act_dim,))
            if with_reference:
                r, (ref_mean, _) = nets.actor_step(reference_params, r, x)
            # the anchor as the reference: its own carry, from its stored state at the window
            # start, along the same inputs (burn-in included); () carry and no output without
            anchor_mean = None
            if with_anchor:
                anc, (anchor_mean, _) = nets.actor_step(anchor_params, anc, x)
            return (a, c, t, r, anc), (a, c, t, feature, ref_mean, anchor_mean)

        init = (start.actor, start.critic, start.critic, start.reference, start.anchor)
        _, (a_seq, c_seq, t_seq, feature, ref_mean, anchor_mean) = jax.lax.scan(
            step, init, (batch.xs, batch.resets)
        )
        if burn:
            entering = jax.tree.map(lambda x: x[burn - 1], (a_seq, c_seq))
        else:
            entering = (start.actor, start.critic)
        trained = lambda x: x[burn:]  # noqa: E731
        a_seq, t_seq = jax.tree.map(trained, (a_seq, t_seq))
        # the state after step t on the next observation of the same episode: one more step
        _, (next_mean, next_log_std) = nets.actor_step(actor_params, a_seq, batch.next_xs)
        _, next_feature = nets.critic_encode(target_params, t_seq, batch.next_xs)
        return jax.lax.stop_gradient(
            Precomputed(
                actor_in=entering[0],
                critic_in=entering[1],
                next_mean=next_mean,
                next_log_std=next_log_std,
                next_target_feature=next_feature,
                critic_feature=trained(feature),
                reference_mean=trained(ref_mean),
                anchor_mean=None if anchor_mean is None else trained(anchor_mean),
            )
        )

    def trained_unroll(step, params, carry, batch: Batch):
        _, _, ys = unroll(partial(step, params), carry, batch.xs[burn:], batch.resets[burn:])
        return ys

    def critic_loss(critic_params, target_params, pre: Precomputed, log_alpha, batch: Batch, key):
        alpha = jnp.exp(log_alpha)
        feature = trained_unroll(nets.critic_encode, critic_params, pre.critic_in, batch)
        q = nets.critic_q(critic_params, feature, batch.actions, batch.privileged)  # (T, B, 2)
        next_action, next_logp = distributions.sample(key, pre.next_mean, pre.next_log_std)
        next_q = jnp.min(
            nets.critic_q(
                target_params, pre.next_target_feature, next_action, batch.next_privileged
            ),
            axis=-1,
        )
        target = batch.rewards + gamma * (1.0 - batch.terminated) * (next_q - alpha * next_logp)
        target = jax.lax.stop_gradient(target)
        err = jnp.square(q - target[..., None]).sum(-1)  # sum over the twins
        loss = 0.5 * masked_mean(err, batch.valid)
        return loss, {
            "critic_loss": loss,
            "q": masked_mean(q.mean(-1), batch.valid),
            "target_q": masked_mean(target, batch.valid),
        }

    def actor_loss(
        actor_params,
        critic_params,
        pre: Precomputed,
        log_alpha,
        batch: Batch,
        masks: tuple[jax.Array, jax.Array],
        key,
        grasp_weight: jax.Array | None = None,
    ):
        m_exp, m_grasp = masks
        alpha = jax.lax.stop_gradient(jnp.exp(log_alpha))
        step = partial(nets.actor_step, actor_params)
        _, carries, (mean, log_std) = unroll(
            step, pre.actor_in, batch.xs[burn:], batch.resets[burn:]
        )
        action, logp = distributions.sample(key, mean, log_std)
        # the critics as they were before this update (their encodings come from `prepare`)
        frozen_critics = jax.lax.stop_gradient(critic_params)
        q = jnp.min(
            nets.critic_q(frozen_critics, pre.critic_feature, action, batch.privileged), axis=-1
        )
        l_grasp = alpha * logp - q  # Eq. 3
        grasp = masked_mean(l_grasp, m_grasp)
        metrics = {"actor_grasp_loss": grasp, "entropy": -masked_mean(logp, m_grasp)}
        loss = (w_grasp if grasp_weight is None else grasp_weight) * grasp
        if with_reference:
            l_exp = action_gap(mean, pre.reference_mean)  # Eq. 2: |.|^2 / N_a
            exp = masked_mean(l_exp, m_exp)
            loss = loss + w_exp * exp
            metrics["actor_exploration_loss"] = exp
        if w_imit > 0 and batch.imitate is not None:
            # imitation of the grasp guide's teacher (guide.imitate: where it acted, or all)
            err = distributions.mode(mean) - batch.teacher_actions
            l_imit = jnp.mean(jnp.square(err), axis=-1)
            imit = masked_mean(l_imit, batch.valid * batch.imitate)
            loss = loss + w_imit * imit
            metrics["actor_imitation_loss"] = imit
            metrics["imitated_share"] = masked_mean(batch.imitate, batch.valid)
        if w_phase > 0:
            # the phase read off the last GRU state the MLP head acts on (beyond the paper)
            logit = phase_reading.logits(actor_params, carries[-1])
            reading, p_metrics = phase_reading.reading_loss(logit, batch.phase, batch.valid)
            loss = loss + w_phase * reading
            metrics.update(p_metrics)
        if with_anchor:
            # the fine-tuning anchor: the starting actor's own deterministic action, a
            # trust region that keeps what the guide's imitation held during training
            m_anchor = anchor_mask(batch.phase, batch.valid, cfg.finetune.anchor_phases)
            anchor = masked_mean(action_gap(mean, pre.anchor_mean), m_anchor)
            loss = loss + w_anchor * anchor
            metrics["actor_anchor_loss"] = anchor
            metrics["anchored_share"] = masked_mean(m_anchor, batch.valid)
        metrics["actor_loss"] = loss
        return loss, (metrics, jax.lax.stop_gradient(logp))

    def alpha_loss(log_alpha, logp: jax.Array, m_grasp: jax.Array):
        # d/dlog_alpha of alpha * (-logp - target): alpha rises when entropy is below target
        alpha = jnp.exp(log_alpha)
        loss = masked_mean(alpha * (-logp - target_entropy), m_grasp)
        return loss, {"alpha_loss": loss, "alpha": alpha}

    return prepare, critic_loss, actor_loss, alpha_loss
