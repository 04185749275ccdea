"""The grasp guide (jaxiil.agents.guide): who acts, what is stored, what is counted, and the
imitation term of the actor loss."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from jaxiil.agents import distributions, replay
from jaxiil.agents.envs import make_env
from jaxiil.agents.guide import Guide, make_guide
from jaxiil.agents.losses import make_batch, make_losses, unroll_window
from jaxiil.agents.networks import Networks
from jaxiil.agents.train import collect_sequences, compiled, init_state
from jaxiil.errors import InputError

from .conftest import make_cfg


@pytest.mark.parametrize(
    "section, message",
    [
        ({"policy": "teleop"}, "guide.policy"),
        ({"envs": 1.5}, "guide.envs"),
        ({"imitation_weight": -1.0}, "guide.imitation_weight"),
        ({"approach_steps": 0}, "guide.approach_steps"),
        ({"curl": 1.5}, "guide.curl"),
        ({"policy": "finger_touch", "root": 0.0}, "guide.root"),
        ({"policy": "finger_oracle", "root": 0.07}, "guide.policy finger_oracle has none"),
        ({"share": 0.5}, "unknown key guide.share"),
    ],
)
def test_a_bad_guide_section_is_named(section, message):
    with pytest.raises(InputError, match=message):
        make_cfg(guide=section)


def test_no_guide_unless_asked_and_none_for_the_memory_task():
    cfg = make_cfg()
    assert not cfg.uses_guide and make_guide(cfg.guide, None, 16) is None
    assert (
        make_guide(make_cfg(guide={"policy": "finger_oracle", "envs": 0.0}).guide, None, 16) is None
    )
    env = make_env("memory", {"length": 4})
    for policy in ("finger_oracle", "finger_blind", "finger_touch"):
        with pytest.raises(InputError, match=f"{policy} needs the blind_grasp env"):
            make_guide(make_cfg(guide={"policy": policy}).guide, env, 16)


def test_the_guide_acts_only_in_its_envs_and_only_where_its_teacher_is_active():
    teacher_action = jnp.array([0.5, -0.5])
    # a teacher active in the envs whose state says so (here: odd envs)
    guide = Guide(envs=3, teach=lambda s, m, p, r: (teacher_action, s % 2 == 1, m))
    policy = jnp.zeros((6, 2))
    step = guide.apply(jnp.arange(6), policy)
    np.testing.assert_array_equal(np.asarray(step.taught), [1, 1, 1, 0, 0, 0])
    np.testing.assert_array_equal(np.asarray(step.guided), [0, 1, 0, 0, 0, 0])
    np.testing.assert_array_equal(np.asarray(step.actions[1]), [0.5, -0.5])
    np.testing.assert_array_equal(np.asarray(step.actions)[[0, 2, 3, 4, 5]], np.zeros((5, 2)))
    # the teacher's view of every env, taught or not: DAgger's labels
    np.testing.assert_array_equal(np.asarray(step.teacher_active), [0, 1, 0, 1, 0, 1])
    np.testing.assert_array_equal(np.asarray(step.teacher_action), np.tile([0.5, -0.5], (6, 1)))


def test_guided_collection_stores_the_teachers_actions_and_counts_only_the_policys_episodes():
    """On the memory task with a teacher that always acts: the first envs store its action and
    the guided flag, the others their own sampled actions; their episodes are not counted."""
    cfg = make_cfg(iil={"start": 0.0, "floor": 0.0})  # the SAC ablation's iil stage: no reference
    env = make_env(cfg.env.name, cfg.env.kwargs)
    base, _ = compiled(cfg, env, "iil")
    n, taught = cfg.loop.num_envs, 4
    action = jnp.full((base.nets.act_dim,), 0.25)
    teacher = Guide(taught, lambda s, m, p, r: (action, jnp.asarray(True), m))
    ctx = dataclasses.replace(base, guide=teacher)
    plain = init_state(base, jax.random.key(0), reference_params=None)
    state = init_state(ctx, jax.random.key(0), reference_params=None)
    assert plain.buffer.data.guided is None and state.buffer.data.guided is not None
    collect = jax.jit(collect_sequences, static_argnums=(0, 3))
    state, stats = collect(ctx, state, jax.random.key(1), "sample")
    _, plain_stats = collect(base, plain, jax.random.key(1), "sample")
    data = jax.tree.map(lambda x: x[:n, cfg.replay.burn_in :], state.buffer.data)
    guided = np.asarray(data.guided)
    assert np.all(guided[:taught] == 1.0) and np.all(guided[taught:] == 0.0)
    np.testing.assert_allclose(np.asarray(data.action[:taught]), 0.25)
    assert not np.any(np.isclose(np.asarray(data.action[taught:]), 0.25))
    # the teacher's view is stored in every env: DAgger's labels where the policy acted
    np.testing.assert_allclose(np.asarray(data.teacher_action), 0.25)
    assert np.all(np.asarray(data.teacher_active) == 1.0)
    # the memory task's episodes are shorter than an iteration: every env finished some
    episodes_per_env = float(plain_stats.episodes) / n
    assert episodes_per_env >= 1
    np.testing.assert_allclose(float(stats.episodes), episodes_per_env * (n - taught))
    np.testing.assert_allclose(float(stats.guide_episodes), episodes_per_env * taught)


def _guided_batch(nets, cfg, key, target, b=16):
    """Random windows from episode starts, imitated on the second half of each window (the
    teacher's actions there: `target`'s deterministic actions along the same observations),
    random labels on the first half, which the imitation mask leaves out."""
    length = cfg.seq_len
    ks = jax.random.split(key, 3)
    seq = replay.empty_transitions((b, length), nets.obs_dim, nets.act_dim, guided=True)
    seq = seq.replace(
        obs=jax.random.normal(ks[0], (b, length, nets.obs_dim)),
        next_obs=jax.random.normal(ks[1], (b, length, nets.obs_dim)),
        reset=jnp.zeros((b, length), bool).at[:, 0].set(True),
        valid=jnp.ones((b, length)),
        phase=jnp.ones((b, length), jnp.int32),
    )
    batch = make_batch(nets, cfg, "iil", seq, nets.zero_state((b,)))
    _, (mean, _) = unroll_window(nets.actor_step, target, batch.start.actor, batch, 0)
    t = batch.actions.shape[0]
    imitate = (jnp.arange(t) >= t // 2).astype(jnp.float32)[:, None] * jnp.ones((t, b))
    noise = jax.random.uniform(ks[2], batch.actions.shape, minval=-1, maxval=1)
    teacher = jnp.where(imitate[..., None] > 0, distributions.mode(mean), noise)
    return batch.replace(imitate=imitate, teacher_actions=teacher)


def test_the_imitation_term_alone_makes_the_iip_reproduce_the_guides_actions():
    """Grasp and exploration weights 0: the IIP's deterministic actions converge to the guide's
    on the guided steps of unseen windows, and the policy's own (random) actions elsewhere in
    the windows do not pull it."""
    cfg = make_cfg(
        replay={"burn_in": 0},
        iil={"grasp_weight": 0.0, "exploration_weight": 0.0},
        guide={"policy": "finger_oracle", "imitation_weight": 1.0},
    )
    nets = Networks(obs_dim=3, act_dim=2, cfg=cfg.network)
    target = nets.init_actor(jax.random.key(10))
    target = jax.tree_util.tree_map_with_path(
        lambda p, x: 4.0 * x if "mean" in jax.tree_util.keystr(p) else x, target
    )
    iip = nets.init_actor(jax.random.key(11))
    critic = nets.init_critics(jax.random.key(1))
    prepare, _, actor_loss, _ = make_losses(nets, cfg, "iil")
    tx = optax.adam(1e-2)

    def errors(params, batch):
        _, (m, _) = unroll_window(nets.actor_step, params, batch.start.actor, batch, 0)
        err = jnp.mean((distributions.mode(m) - batch.teacher_actions) ** 2, axis=-1)
        g = batch.imitate
        return jnp.sum(err * g) / jnp.sum(g), jnp.sum(err * (1 - g)) / jnp.sum(1 - g)

    @jax.jit
    def train(params, key):
        def step(carry, k):
            params, opt = carry
            k_batch, k_loss = jax.random.split(k)
            batch = _guided_batch(nets, cfg, k_batch, target)
            pre = prepare(params, critic, critic, params, batch)
            zero = jnp.zeros_like(batch.valid)
            grads, (metrics, _) = jax.grad(actor_loss, has_aux=True)(
                params, critic, pre, jnp.log(0.1), batch, (zero, batch.valid), k_loss
            )
            upd, opt = tx.update(grads, opt, params)
            return (optax.apply_updates(params, upd), opt), metrics["actor_imitation_loss"]

        (params, _), losses = jax.lax.scan(
            step, (params, tx.init(params)), jax.random.split(key, 800)
        )
        return params, losses

    held_out = _guided_batch(nets, cfg, jax.random.key(99), target, b=64)
    before, _ = errors(iip, held_out)
    trained, losses = train(iip, jax.random.key(5))
    after, unguided = errors(trained, held_out)
    assert float(losses[-50:].mean()) < 0.1 * float(losses[0])
    assert float(after) < 0.05 * float(before), (before, after)
    # the random actions of the unguided steps stay as far off as random actions are
    assert float(unguided) > 0.2


def test_without_guided_steps_the_imitation_term_is_zero():
    cfg = make_cfg(replay={"burn_in": 0}, guide={"policy": "finger_oracle"})
    nets = Networks(obs_dim=3, act_dim=2, cfg=cfg.network)
    actor, critic = nets.init_actor(jax.random.key(0)), nets.init_critics(jax.random.key(1))
    batch = _guided_batch(nets, cfg, jax.random.key(2), actor, b=4)
    batch = batch.replace(imitate=jnp.zeros_like(batch.imitate))
    prepare, _, actor_loss, _ = make_losses(nets, cfg, "iil")
    pre = prepare(actor, critic, critic, actor, batch)
    zero = jnp.zeros_like(batch.valid)
    _, (metrics, _) = actor_loss(
        actor, critic, pre, jnp.log(0.1), batch, (zero, batch.valid), jax.random.key(3)
    )
    assert float(metrics["actor_imitation_loss"]) == 0.0


@pytest.mark.parametrize("imitate", ["guided", "all"])
def test_the_imitation_mask_is_the_guides_steps_or_every_step_the_teacher_labels(imitate):
    cfg = make_cfg(replay={"burn_in": 2}, guide={"policy": "finger_oracle", "imitate": imitate})
    nets = Networks(obs_dim=3, act_dim=2, cfg=cfg.network)
    length = cfg.seq_len
    seq = replay.empty_transitions((1, length), 3, 2, guided=True)
    active = (jnp.arange(length) >= 3).astype(jnp.float32)[None]  # contact after step 3
    guided = active * (jnp.arange(length) % 2 == 0)[None]  # the guide acted on some of them
    seq = seq.replace(
        guided=guided,
        teacher_active=active,
        teacher_action=jnp.arange(2 * length, dtype=jnp.float32).reshape(1, length, 2),
        valid=jnp.ones((1, length)),
    )
    batch = make_batch(nets, cfg, "iil", seq, nets.zero_state((1,)))
    want = (guided if imitate == "guided" else active)[0, 2:]
    np.testing.assert_array_equal(np.asarray(batch.imitate[:, 0]), np.asarray(want))
    np.testing.assert_array_equal(
        np.asarray(batch.teacher_actions[:, 0]), np.asarray(seq.teacher_action[0, 2:])
    )


GRASPABLE = Path(__file__).resolve().parents[2] / "experiments" / "configs" / "arm_graspable.yaml"


def test_the_guide_in_the_reality_model_reads_the_simulated_arm_inside_it():
    """A policy trained with effects in its simulator (`jaxiil gap adapt --diagnosis`) keeps its
    run's guide: the teacher then reads the arm inside the reality-model state (and inside a
    mapped env's state), and acts there exactly as on that arm in the nominal simulator."""
    from jaxiil.arm.register import blind_grasp
    from jaxiil.reality import mapper as mp
    from jaxiil.reality.adapt_env import MappedEnv
    from jaxiil.reality.model import RealityEnv

    nominal = blind_grasp(config=str(GRASPABLE))
    real = RealityEnv(nominal, "imu_misalignment=5", seed=0)  # a sensing effect: same arm
    spec = mp.MapperSpec(real.observation_size, (8,))
    mapped = MappedEnv(real, spec, mp.init_params(spec, jax.random.key(1)))
    _, state = real.reset(jax.random.key(0), real.default_params)
    dt = nominal.config.task.control_dt
    arm = state.env.replace(
        step=jnp.asarray(9, jnp.int32), encounter=jnp.asarray(True), encounter_time=jnp.asarray(dt)
    )
    touched = state.replace(env=arm)
    section = make_cfg(guide={"policy": "finger_oracle"}).guide
    want = make_guide(section, nominal, 4).apply(
        jax.tree.map(lambda x: x[None], arm), jnp.zeros((1, 4))
    )
    assert bool(want.teacher_active[0])  # after the contact: the teacher has a plan
    batch = lambda s: jax.tree.map(lambda x: x[None], s)  # noqa: E731
    for env, s in ((real, touched), (mapped, dataclasses.replace(
        mapped.reset(jax.random.key(0), mapped.default_params)[1], inner=touched
    ))):  # fmt: skip
        got = make_guide(section, env, 4).apply(batch(s), jnp.zeros((1, 4)))
        np.testing.assert_array_equal(np.asarray(got.teacher_action), want.teacher_action)
        assert bool(got.guided[0])


def test_the_two_touch_guide_carries_its_memory_through_the_steps_and_acts_from_the_touch():
    """`guide.policy: finger_touch` builds jaxiil.arm.touch_grasp's teacher with its memory:
    silent before a touch, acting from it, its memory reset where an episode starts."""
    from jaxiil.arm import touch_grasp as tg
    from jaxiil.arm.register import blind_grasp

    env = blind_grasp(config=str(GRASPABLE.with_name("arm_graspable_20s.yaml")))
    guide = make_guide(make_cfg(guide={"policy": "finger_touch", "envs": 0.5}).guide, env, 2)
    assert guide.envs == 1
    _, state = env.reset(jax.random.key(0), env.default_params)
    both = jax.tree.map(lambda x: jnp.stack([x, x]), state)
    touched = jax.tree.map(lambda x: jnp.stack([x, x]), state.replace(encounter=jnp.asarray(True)))
    memory = guide.initial_memory(2)
    policy = jnp.full((2, 4), 0.3)
    no = jnp.zeros(2, bool)
    step = guide.apply(both, policy, memory, jnp.zeros((2, 4)), no)
    assert not np.any(step.guided) and np.all(np.asarray(step.memory.mode) == tg.SEARCH)
    step = guide.apply(touched, policy, step.memory, policy, no)
    np.testing.assert_array_equal(np.asarray(step.guided), [True, False])  # only its env
    assert np.all(np.asarray(step.memory.mode) == tg.REPOSITION)
    np.testing.assert_array_equal(np.asarray(step.actions[1]), np.asarray(policy[1]))
    step = guide.apply(both, policy, step.memory, policy, jnp.array([True, False]))
    np.testing.assert_array_equal(np.asarray(step.memory.mode), [tg.SEARCH, tg.REPOSITION])


def test_a_plan_override_reaches_the_two_touch_teacher_and_is_refused_for_the_others():
    """`make_guide(..., plan=...)` (the probes' other plans): the reposition at half speed
    moves the base half as far from the same first touch; the tendons are the same."""
    from jaxiil.arm import touch_grasp as tg
    from jaxiil.arm.register import blind_grasp

    env = blind_grasp(config=str(GRASPABLE.with_name("arm_graspable_20s.yaml")))
    _, state = env.reset(jax.random.key(0), env.default_params)
    touched = jax.tree.map(lambda x: x[None], state.replace(encounter=jnp.asarray(True)))
    section = make_cfg(guide={"policy": "finger_touch", "envs": 1.0}).guide

    def first_action(plan):
        guide = make_guide(section, env, 1, plan)
        step = guide.apply(
            touched,
            jnp.zeros((1, 4)),
            guide.initial_memory(1),
            jnp.array([[0.0, 0.0, 1.0, 0.0]]),
            jnp.zeros(1, bool),
        )
        assert int(step.memory.mode[0]) == tg.REPOSITION
        return np.asarray(step.teacher_action[0])

    full, half = first_action(None), first_action({"reposition_speed": 0.5})
    assert np.linalg.norm(full[2:]) > 0.1  # it does move the base
    np.testing.assert_allclose(half[2:], 0.5 * full[2:], rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose(half[:2], full[:2])
    oracle = make_cfg(guide={"policy": "finger_oracle", "envs": 1.0}).guide
    with pytest.raises(InputError, match="plan override is for the two-touch teachers"):
        make_guide(oracle, env, 1, {"keep_out": 0.1})


def test_guide_root_moves_the_two_touch_sweep_start_and_defaults_to_the_plans_own():
    """`guide.root` is touch_grasp.TouchGrasp.root: the same teacher as the plan override,
    its default the plan's, and a farther start sends the reposition elsewhere."""
    from jaxiil.arm import touch_grasp as tg
    from jaxiil.arm.register import blind_grasp

    assert make_cfg().guide.root == tg.TouchGrasp.root
    env = blind_grasp(config=str(GRASPABLE.with_name("arm_graspable_20s.yaml")))
    _, state = env.reset(jax.random.key(0), env.default_params)
    touched = jax.tree.map(lambda x: x[None], state.replace(encounter=jnp.asarray(True)))

    def first_action(section, plan=None):
        cfg = make_cfg(guide={"policy": "finger_touch_arm", "envs": 1.0, **section}).guide
        guide = make_guide(cfg, env, 1, plan)
        step = guide.apply(
            touched,
            jnp.zeros((1, 4)),
            guide.initial_memory(1),
            jnp.array([[0.0, 0.0, 1.0, 0.0]]),
            jnp.zeros(1, bool),
        )
        return np.asarray(step.teacher_action[0]), np.asarray(step.memory.estimate[0])

    (default, estimate), (farther, same) = first_action({}), first_action({"root": 0.07})
    np.testing.assert_array_equal(same, estimate)  # the first touch's estimate is the same
    np.testing.assert_array_equal(farther, first_action({}, {"root": 0.07})[0])
    assert np.abs(farther[2:] - default[2:]).max() > 1e-3


@pytest.mark.parametrize("policy", ["finger_oracle", "finger_blind"])
def test_guide_curl_sets_how_tight_the_teachers_finger_closes(policy):
    """`guide.curl` is tendon 2's command once the teacher's curl is done (the default 0.65,
    the plan's own); the elbow and the timing do not change with it."""
    from jaxiil.arm import scripted
    from jaxiil.arm.register import blind_grasp

    env = blind_grasp(config=str(GRASPABLE.with_name("arm_graspable_20s.yaml")))
    task_steps, dt = env.config.task.task_steps, env.config.task.control_dt
    _, state = env.reset(jax.random.key(0), env.default_params)
    # touched at step 1: by the last step before the lift the whole plan has run
    done = state.replace(
        step=jnp.asarray(task_steps - 1, jnp.int32),
        encounter=jnp.asarray(True),
        encounter_time=jnp.asarray(dt),
    )
    batch = jax.tree.map(lambda x: x[None], done)
    plan = scripted.finger_grasp(env)

    def final(section):
        guide = make_guide(make_cfg(guide={"policy": policy, "envs": 1.0, **section}).guide, env, 1)
        step = guide.apply(
            batch, jnp.zeros((1, 4)), guide.initial_memory(1), jnp.ones((1, 4)), jnp.zeros(1, bool)
        )
        assert bool(step.teacher_active[0])
        return np.asarray(step.teacher_action[0])

    default, tight = final({}), final({"curl": 0.7})
    np.testing.assert_allclose(default[:2], [plan.elbow_final, 0.65], atol=1e-6)
    np.testing.assert_allclose(tight[:2], [plan.elbow_final, 0.7], atol=1e-6)
