"""The reality model on the arm: zero effects are the nominal env, each effect changes what it
should, the closed-loop env API, and the trial logs it writes."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxiil.arm import base as base_mod
from jaxiil.arm.env import BlindGraspEnv
from jaxiil.reality import effect_params as ep
from jaxiil.reality import model, physics, trials
from jaxiil.reality.effects import parse_effects
from jaxiil.reality.rotations import np_geodesic_deg
from jaxiil.rod.strains import curvature


@pytest.fixture(scope="module")
def setup():
    cfg = trials.trial_config(seconds=1.4)  # 7 control steps
    return cfg, BlindGraspEnv(cfg)


def test_physics_effects_change_their_parameters_and_nothing_else(setup):
    cfg, env = setup
    nominal = env.default_params
    elements = env.imu_elements
    fx = ep.resolve(parse_effects("stiffness=1.0,imu_mass=5,tendon_slack=2,base_lag=0.3"))
    p = physics.apply_effects(cfg, elements, nominal, fx, resettle=False)
    u0, u1 = nominal.rod_unit, p.rod_unit
    np.testing.assert_allclose(u1.bend_stiffness, 2.0 * u0.bend_stiffness, rtol=1e-6)
    np.testing.assert_allclose(u1.shear_stiffness, 2.0 * u0.shear_stiffness, rtol=1e-6)
    added = np.asarray(u1.node_mass - u0.node_mass)
    assert added.sum() == pytest.approx(4 * 0.005, rel=1e-5)
    for e in elements:  # half of each IMU on each node of its element
        assert added[e] >= 0.0025 - 1e-7 and added[e + 1] >= 0.0025 - 1e-7
    np.testing.assert_allclose(p.tendon_rest_length, nominal.tendon_rest_length + 0.002, rtol=1e-6)
    want = base_mod.design_gains(
        cfg.base.settling_time + 0.3, cfg.base.overshoot, cfg.base.integral_pole_ratio
    )
    assert float(p.kp) == pytest.approx(want.kp, rel=1e-5)
    assert float(p.ki) == pytest.approx(want.ki, rel=1e-5)
    untouched = ("tendon_offsets", "tendon_anchors", "max_pull", "base_start", "gravity")
    for name in untouched:
        np.testing.assert_array_equal(getattr(p, name), getattr(nominal, name))
    # zero magnitudes: every leaf bit for bit, the rest state included
    same = physics.apply_effects(cfg, elements, nominal, ep.nominal_effects(), resettle=True)
    for a, b in zip(jax.tree.leaves(same), jax.tree.leaves(nominal), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


@pytest.fixture(scope="module")
def rollouts(setup):
    """One trial replayed under several effect sets (one compiled batch)."""
    cfg, env = setup
    design = trials.design(1, 3, cfg)
    k = design["actions"].shape[1]
    acts = np.repeat(design["actions"], 4, 0)
    acts[:, :, 0] = np.linspace(-1.0, 1.0, k)  # tendon 1 pulled progressively
    sets = ["", "imu_misalignment=5", "stiffness=1.0", "precurvature=1.0"]
    fx = model.stack_effects([ep.resolve(parse_effects(s, seed=2)) for s in sets])
    renv = model.nominal_env(env)
    place = model.Placement(
        xy=jnp.asarray(np.repeat(design["object_xy"], 4, 0)),
        yaw=jnp.asarray(np.repeat(design["object_yaw"], 4, 0)),
    )
    out = model.batched_rollout(
        renv, fx, jnp.asarray(acts), place, jnp.stack([jax.random.PRNGKey(0)] * 4)
    )
    out = {k: np.asarray(v) for k, v in out.items()}
    return dict(
        zip(sets, [{k: v[i] for k, v in out.items()} for i in range(4)], strict=True)
    ), acts[0]


def test_zero_effects_replay_the_nominal_env_exactly(setup, rollouts):
    _, env = setup
    outs, acts = rollouts
    params = env.default_params
    obs, state = env.reset(jax.random.PRNGKey(0), params)
    # the same object placement as the rollout
    rs = model.place_object(
        model.RealityState(env=state, actuation=None, sense=None),
        model.Placement(
            xy=jnp.asarray(trials.design(1, 3, env.config)["object_xy"][0]),
            yaw=jnp.asarray(trials.design(1, 3, env.config)["object_yaw"][0]),
        ),
    )
    state = rs.env
    step = jax.jit(env.step)
    got = [np.asarray(obs)]
    for a in acts[:-1]:
        obs, state, *_ = step(jax.random.PRNGKey(0), state, jnp.asarray(a), params)
        got.append(np.asarray(obs))
    # the batched (vmapped) and the single-env compilations round float32 differently: equal
    # to ~1e-4 in the matrix entries (0.006 deg), not bit for bit
    np.testing.assert_allclose(outs[""]["obs"], np.stack(got), atol=2e-4)


def test_misalignment_is_a_constant_angle_and_body_effects_move_the_arm(rollouts):
    outs, _ = rollouts
    r = {k: v["obs"].reshape(-1, 4, 3, 3) for k, v in outs.items()}
    np.testing.assert_allclose(np_geodesic_deg(r[""], r["imu_misalignment=5"]), 5.0, atol=1e-3)
    # the same motion, exactly: its true orientations are the nominal's
    np.testing.assert_array_equal(
        outs[""]["orientations"], outs["imu_misalignment=5"]["orientations"]
    )
    # a pre-curved arm hangs bent (the rest differs), a stiffer one does not
    assert np_geodesic_deg(r[""][0], r["precurvature=1.0"][0]).max() > 1.0
    assert np_geodesic_deg(r[""][0], r["stiffness=1.0"][0]).max() < 0.2


def test_reality_env_runs_closed_loop_with_the_env_api(setup):
    _, env = setup
    renv = model.RealityEnv(env, "imu_misalignment=3,actuator_latency=100,sensor_latency=50", 1)
    params = renv.default_params
    # cached per (config, effects): a second access and an equal env do not re-settle
    assert renv.default_params is params
    same = model.RealityEnv(env, "imu_misalignment=3,actuator_latency=100,sensor_latency=50", 1)
    assert same.default_params is params
    other = model.RealityEnv(env, "imu_misalignment=3", 1)
    assert other.default_params is not params
    obs, state = renv.reset(jax.random.PRNGKey(1), params)
    assert obs.shape == (36,) and obs.dtype == jnp.float32
    step = jax.jit(renv.step)
    for _ in range(2):
        action = -0.5 * obs[:4]  # a "policy" that reads its observation
        obs, state, reward, term, trunc, info = step(jax.random.PRNGKey(2), state, action, params)
    assert obs.shape == (36,) and reward.shape == () and not bool(term | trunc)
    for key in ("terminal_obs", "phase", "success", "imu_raw", "obs_true", "executed_action"):
        assert key in info
    assert info["imu_raw"].shape == (env.config.task.samples_per_step, 4, 6)


def test_doubling_the_stiffness_halves_a_soft_tendons_bend():
    """A tendon of tension T at offset rho bends the arm to kappa = T rho / (E I) (a constant
    moment, Euler-Bernoulli); the reality model's `stiffness = 1` doubles E, so the bend halves.

    Designed where E sets the bend: a soft tendon (100 N/m, so T is set by the spool's pull,
    not by the arm's shape, as with the default 1e4 N/m tendon), routed straight, and no gravity
    (the hanging arm's own weight resists a bend ~8 times more than E I does at this size).
    """
    cfg = trials.trial_config(
        {
            "arm": {"damping": 10.0},  # at rest within the hold
            "tendons": {"stiffness": 100.0, "routing": "straight"},
            "task": {"settle_time": 0.2},
        },
        seconds=3.4,
    )
    renv = model.nominal_env(BlindGraspEnv(cfg))
    e, rho = cfg.arm.youngs_modulus, cfg.tendons.offset
    inertia = np.pi * cfg.arm.radius**4 / 4.0
    # hold tendon 1 at a 10 mm pull, base still, until the arm is at rest (3 s, damped)
    acts = jnp.tile(jnp.array([-0.6, -1.0, 0.0, 0.0], jnp.float32), (15, 1))

    def hold(stiffness):
        fx = ep.with_scalar(ep.nominal_effects(), "stiffness", stiffness)
        p = renv.make_params(fx)
        unit = p.env.rod_unit.replace(gravity=jnp.zeros_like(p.env.rod_unit.gravity))
        p = p.replace(env=p.env.replace(rod_unit=unit, gravity=jnp.zeros(3)))
        _, st = renv.reset(jax.random.PRNGKey(0), p)
        st = model.place_object(st, model.no_object())

        def step(s, a):
            _, s, _, _, _, info = renv.step(jax.random.PRNGKey(0), s, a, p)
            return s, info["tension"][0]

        st, tension = jax.lax.scan(step, st, acts)
        kappa = curvature(p.env.rod_unit, st.env.rod.Q)  # (3, n - 1)
        return jnp.linalg.norm(kappa[:2], axis=0), tension

    kappas, tensions = jax.jit(jax.vmap(hold))(jnp.array([0.0, 1.0]))
    (k1, k2), (t1, t2) = np.asarray(kappas), np.asarray(tensions)
    for t in (t1, t2):  # held, at rest, taut
        assert t[-1] == pytest.approx(t[-4], rel=1e-4) and t[-1] > 0.5
    # measured: 0.3608 vs 0.3589 1/m at E, 0.1991 vs 0.1986 at 2 E, uniform along the arm to
    # 1e-4 (the discrete rod's constant-moment bend is exact; the rest is the tendon's small
    # axial load and the arm's own shortening)
    for kappa, tension, modulus in ((k1, t1, e), (k2, t2, 2.0 * e)):
        predicted = tension[-1] * rho / (modulus * inertia)
        np.testing.assert_allclose(kappa[:-1], predicted, rtol=0.02)
    # the ratio, with the tensions' own change (the stiffer arm shortens the tendon less:
    # 0.731 N vs 0.808 N)
    ratio = (k1[:-1].mean() / k2[:-1].mean()) / (t1[-1] / t2[-1])
    assert ratio == pytest.approx(2.0, rel=0.01)


def test_stepping_trials_together_equals_one_trial_at_a_time():
    """rollout_batch (the nominal env's step_batch, rod batch-minor) against vmap(rollout)."""
    with jax.enable_x64(True):
        cfg = trials.trial_config(seconds=0.6)  # 3 control steps
        renv = model.nominal_env(BlindGraspEnv(cfg))
        design = trials.design(1, 3, cfg)
        sets = ["imu_misalignment=5", "stiffness=1.0,tendon_friction=0.3", "imu_filter=1"]
        fx = model.stack_effects([ep.resolve(parse_effects(s, seed=2)) for s in sets])
        acts = np.repeat(design["actions"][:, :3], 3, 0)
        acts[:, :, 0] = [[0.2, 0.9, -0.5]] * 3  # tendon 1 pulled and released
        place = model.Placement(
            xy=jnp.asarray(np.repeat(design["object_xy"], 3, 0)),
            yaw=jnp.asarray(np.repeat(design["object_yaw"], 3, 0)),
        )
        keys = jnp.stack([jax.random.PRNGKey(i) for i in range(3)])
        params = jax.vmap(lambda f: renv.make_params(f, resettle=False))(fx)
        # the XLA path: equal to 1e-9 (the fused kernel rounds the env's float32 outputs, obs
        # and raw IMU samples, a few ulps differently; tests/arm/test_native_env.py holds it
        # to the XLA path before that cast)
        together = jax.jit(model.rollout_batch, static_argnums=(0, 5))(
            renv, params, jnp.asarray(acts), place, keys, "xla"
        )
        alone = jax.jit(jax.vmap(model.rollout, in_axes=(None, 0, 0, 0, 0)), static_argnums=0)(
            renv, params, jnp.asarray(acts), place, keys
        )
        assert set(together) == set(alone)
        for name in ("obs", "obs_end", "orientations", "imu_raw", "base_target", "r0"):
            np.testing.assert_allclose(
                np.asarray(together[name]), np.asarray(alone[name]), atol=1e-9, err_msg=name
            )
        # the trials differ from each other: each got its own effects and actions
        assert np.max(np.abs(np.asarray(together["obs"][0] - together["obs"][1]))) > 1e-3


def _three_envs(env, renv, effects: str, n: int = 3):
    """Shared RealityParams of `effects` (no re-settling), and n reset envs of `env` (the
    reality model `renv` or a wrapper of it) with distinct actions."""
    params = renv.make_params(ep.resolve(parse_effects(effects, seed=1)), resettle=False)
    keys = jnp.stack([jax.random.PRNGKey(i) for i in range(n)])
    _, states = jax.vmap(env.reset, in_axes=(0, None))(keys, params)
    actions = jnp.asarray(np.linspace(-0.8, 0.9, 4 * n).reshape(n, 4))
    return params, keys, states, actions


def test_the_trainer_steps_the_reality_model_with_shared_params():
    """The trainer (`train.step_envs`) passes one RealityParams for the whole batch (an effect
    run trains in the reality model, `jaxiil gap adapt`); that must equal vmap(step) with the
    params broadcast. (It once raised: step_batch assumed params per env.)"""
    from jaxiil.agents import train

    with jax.enable_x64(True):
        cfg = trials.trial_config(seconds=0.4)  # 2 control steps
        renv = model.nominal_env(BlindGraspEnv(cfg))
        params, keys, states, actions = _three_envs(
            renv, renv, "stiffness=0.5,actuator_latency=100"
        )
        stepper = train.step_envs(renv, "xla")
        assert stepper.func == renv.step_batch  # the batched path, not vmap(step)
        together = jax.jit(stepper)(keys, states, actions, params)
        alone = jax.jit(jax.vmap(renv.step, in_axes=(0, 0, 0, None)))(keys, states, actions, params)
        for a, b in zip(jax.tree.leaves(together), jax.tree.leaves(alone), strict=True):
            np.testing.assert_allclose(np.asarray(a), np.asarray(b), atol=1e-9)
        with pytest.raises(ValueError, match="params_axis"):
            renv.step_batch(keys, states, actions, params, params_axis=1)


def test_the_trainer_steps_a_mapped_reality_model_batched():
    """Fine-tuning steps the reality model behind a mapper (`MappedEnv`): the trainer takes
    its `step_batch` (the reality model's batched rod, then the mapper per env), which must
    equal vmap(step), the mapper's restart at an episode end included."""
    from jaxiil.agents import train
    from jaxiil.reality import mapper as mp
    from jaxiil.reality.adapt_env import MappedEnv

    with jax.enable_x64(True):
        # 1 task step and a 1-step lift, no hold: the second step ends the episode
        short = {"task": {"lift_time": 0.2, "hold_time": 0.0}}
        cfg = trials.trial_config(short, seconds=0.2)
        assert cfg.task.episode_steps == 2
        renv = model.nominal_env(BlindGraspEnv(cfg))
        spec = mp.MapperSpec(renv.observation_size, (8,))
        mparams = jax.tree.map(lambda x: x + 0.05, mp.init_params(spec, jax.random.key(2)))
        env = MappedEnv(renv, spec, mparams)
        params, keys, states, actions = _three_envs(
            env, renv, "imu_misalignment=5,actuator_latency=100"
        )
        stepper = train.step_envs(env, "xla")
        assert stepper.func == env.step_batch  # the batched path, not vmap(step)
        batched = jax.jit(stepper)
        single = jax.jit(jax.vmap(env.step, in_axes=(0, 0, 0, None)))
        s_b, s_1 = states, states
        for _ in range(2):
            out_b, out_1 = batched(keys, s_b, actions, params), single(keys, s_1, actions, params)
            for a, b in zip(jax.tree.leaves(out_b), jax.tree.leaves(out_1), strict=True):
                np.testing.assert_allclose(np.asarray(a), np.asarray(b), atol=1e-9)
            s_b, s_1 = out_b[1], out_1[1]
        assert bool(jnp.all(out_b[3]))  # the episode ended: the mapper restarted
