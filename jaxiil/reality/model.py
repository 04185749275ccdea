"""The reality model: the nominal blind-grasp env plus unmodelled effects, as a gymnax env.

`RealityEnv(base_env, effects, seed)` has the API and info of `BlindGraspEnv`
(docs/env_contract.md): `reset(key, params) -> (obs, state)` and
`step(key, state, action, params) -> (obs, state, reward, terminated, truncated, info)`, jit-
and vmap-able and auto-resetting, so a policy runs in it closed loop; `default_params` carries
the effects. One step:

    action -> actuation effects (latency, backlash) -> nominal env step, with the physics-level
    effects already in its EnvParams (friction, slack, base lag, stiffness, damping,
    pre-curvature, IMU masses) -> its raw IMU samples -> sensing effects (misalignment, filter,
    latency) -> observation

Shapes (one env): obs (36,) float32 (four sensed rotations, row-major, base to tip), action (4,).
Extra info keys: `imu_raw` (S, 4, 6) what the (misaligned, biased) chips read, `imu_t` (S,),
`imu_orientations_true` (S, 4, 3, 3) and `imu_raw_true` (S, 4, 6) the exact streams
(privileged), `executed_action` (4,) after the actuation effects, `obs_true` (36,) the exact
frames, `base_target` (3,) the commanded base position.

Open loop: `rollout` scans `step` over a trial's logged actions from a given object placement;
`batched_rollout` compiles it over N trials (and per-trial effects) at once, stepping them
together (`rollout_batch`, `RealityEnv.step_batch`: the rod batch-minor).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import jax
import jax.numpy as jnp
from flax import struct

from jaxiil.arm import config as arm_config
from jaxiil.arm import imu, objects
from jaxiil.arm.env import BlindGraspEnv, EnvParams, EnvState, clean_action
from jaxiil.reality import actuation, physics, sensing
from jaxiil.reality.effect_params import EffectParams, nominal_effects, resolve
from jaxiil.reality.effects import EffectSet, parse_effects
from jaxiil.xla_options import fast_jit

FAR_AWAY = 10.0  # m: an object placed here is out of the arm's reach (a log without object)

_PARAMS_CACHE: dict = {}  # RealityEnv.default_params per (config, effect set, float dtype)


@struct.dataclass
class RealityParams:
    """Parameters of the reality model: the env's (effects applied) and the effects'.

    Attributes:
      env: EnvParams with the physics-level effects in them.
      effects: EffectParams (the command- and sensing-level effects read them each step).
    """

    env: EnvParams
    effects: EffectParams


@struct.dataclass
class RealityState:
    """State of one reality-model env.

    Attributes:
      env: the nominal env's EnvState.
      actuation: delay line and backlash (`jaxiil.reality.actuation.ActuationState`).
      sense: filter quaternions, orientation history, noise key (`sensing.SenseState`).
    """

    env: EnvState
    actuation: actuation.ActuationState
    sense: sensing.SenseState


def with_raw(base_env: BlindGraspEnv) -> BlindGraspEnv:
    """The same env with its raw IMU samples switched on (`sensors.raw`; physics unchanged)."""
    if base_env.config.sensors.raw:
        return base_env
    d = arm_config.to_dict(base_env.config)
    d["sensors"]["raw"] = True
    return BlindGraspEnv(arm_config.from_dict(d))


@dataclass(frozen=True)
class RealityEnv:
    """The nominal env plus effects (see the module docstring).

    Args:
      base_env: a BlindGraspEnv (its raw IMU samples are switched on here).
      effects: an EffectSet, or its command-line form "NAME=VALUE,...".
      seed: the effects' seed (overrides the EffectSet's when given).
    """

    base_env: BlindGraspEnv
    effects: EffectSet | str = field(default_factory=EffectSet)
    seed: int | None = None

    def __post_init__(self):
        object.__setattr__(self, "base_env", with_raw(self.base_env))
        eff = self.effects
        if isinstance(eff, str):
            eff = parse_effects(eff, seed=self.seed or 0)
        elif self.seed is not None:
            eff = EffectSet(eff.magnitudes, int(self.seed), eff.options)
        object.__setattr__(self, "effects", eff)

    def __hash__(self):
        return hash((self.base_env, repr(self.effects)))

    # ---- sizes, as the base env ---------------------------------------------------------------
    @property
    def config(self) -> arm_config.ArmEnvConfig:
        return self.base_env.config

    @property
    def observation_size(self) -> int:
        return self.base_env.observation_size

    @property
    def action_size(self) -> int:
        return self.base_env.action_size

    @property
    def privileged_size(self) -> int:
        return self.base_env.privileged_size

    @property
    def n_elem(self) -> int:
        return self.base_env.n_elem

    @property
    def imu_elements(self) -> tuple[int, ...]:
        return self.base_env.imu_elements

    @property
    def control_dt(self) -> float:
        return self.config.task.control_dt

    @property
    def sample_dt(self) -> float:
        return self.control_dt / self.config.task.samples_per_step

    @property
    def history_length(self) -> int:
        return sensing.history_length(self.control_dt, self.config.task.samples_per_step)

    @property
    def delay_length(self) -> int:
        return actuation.delay_length(self.control_dt)

    @property
    def arm_env(self) -> BlindGraspEnv:
        """The nominal arm env inside (its design and params: what a scripted teacher plans
        with)."""
        return self.base_env

    def arm_state(self, state: RealityState) -> EnvState:
        """The simulated arm's EnvState inside a reality-model state (privileged: for a
        training-time teacher, `jaxiil.agents.guide`, never for the policy)."""
        return state.env

    # ---- params ----------------------------------------------------------------------------------
    def make_params(
        self,
        effects: EffectParams,
        env_params: EnvParams | None = None,
        resettle: bool = True,
    ) -> RealityParams:
        """RealityParams of resolved effects (traceable in `effects`: vmap it for a sweep).

        Args:
          effects: EffectParams.
          env_params: nominal EnvParams (default: the base env's).
          resettle: re-settle the arm's rest when a body effect is on (static).
        """
        if env_params is None:
            with jax.ensure_compile_time_eval():  # the env caches them: never cache tracers
                env_params = self.base_env.default_params
        nominal = env_params
        env_p = physics.apply_effects(self.config, self.imu_elements, nominal, effects, resettle)
        return RealityParams(env=env_p, effects=effects)

    @property
    def default_params(self) -> RealityParams:
        """The params of this env's effect set (physics effects applied, rest re-settled).

        Cached per (config, effect set): a body effect re-settles the arm, seconds of
        simulation that every access would otherwise repeat.
        """
        key = (self.config, repr(self.effects), jnp.asarray(0.0).dtype.name)
        if key not in _PARAMS_CACHE:
            with jax.ensure_compile_time_eval():  # concrete arrays even when first asked in a trace
                _PARAMS_CACHE[key] = self.make_params(resolve(self.effects))
        return _PARAMS_CACHE[key]

    # ---- env API -------------------------------------------------------------------------------
    def _init_effects(self, env_state: EnvState, effects: EffectParams):
        r0 = imu.orientations(env_state.rod, self.imu_elements)
        sensed, sense = sensing.init_sense(effects, r0, self.history_length)
        return sensed, actuation.init_actuation(self.delay_length), sense

    def reset(self, key: jax.Array, params: RealityParams) -> tuple[jax.Array, RealityState]:
        """A new episode (as the base env's), the effects' memories at rest.

        Returns:
          (obs (36,) float32, RealityState).
        """
        _, env_state = self.base_env.reset(key, params.env)
        sensed, act, sense = self._init_effects(env_state, params.effects)
        state = RealityState(env=env_state, actuation=act, sense=sense)
        return sensed.reshape(-1).astype(jnp.float32), state

    def step(self, key: jax.Array, state: RealityState, action: jax.Array, params: RealityParams):
        """One control step of the real arm (module docstring), auto-resetting as the base env.

        Args:
          key: PRNG key for this step (an auto-reset's); state: RealityState;
          action: (4,) in [-1, 1]; params: RealityParams.
        Returns:
          (obs (36,) float32, state, reward () float32, terminated () bool, truncated () bool,
           info: the base env's keys plus those of the module docstring).
        """
        executed, act = self._actuate(state, action, params)
        _, env_state, reward, terminated, truncated, info = self.base_env.step(
            key, state.env, executed, params.env
        )
        return self._sense(
            state, executed, act, env_state, reward, terminated, truncated, info, params
        )

    def step_batch(
        self,
        keys: jax.Array,
        states: RealityState,
        actions: jax.Array,
        params: RealityParams,
        params_axis: int | None = None,
        kernel: str = "auto",
    ):
        """`step` for a batch of envs (a leading axis on keys, states and actions).

        The actuation and sensing effects run per env under vmap; the nominal env's step runs
        as `BlindGraspEnv.step_batch` (the rod batch-minor; `kernel` as there), which is where
        the time goes. Same results as `jax.vmap(step, in_axes=(0, 0, 0, params_axis))` to
        float round-off.

        Args:
          params: RealityParams shared by every env (params_axis None: what the trainer
            passes) or with a leading env axis (params_axis 0: effects drawn per trial).
        """
        if params_axis not in (None, 0):
            raise ValueError(f"params_axis must be None or 0, got {params_axis!r}")
        executed, act = jax.vmap(self._actuate, in_axes=(0, 0, params_axis))(
            states, actions, params
        )
        _, env_states, reward, terminated, truncated, info = self.base_env.step_batch(
            keys, states.env, executed, params.env, params_axis=params_axis, kernel=kernel
        )
        return jax.vmap(self._sense, in_axes=(0, 0, 0, 0, 0, 0, 0, 0, params_axis))(
            states, executed, act, env_states, reward, terminated, truncated, info, params
        )

    def _actuate(self, state: RealityState, action: jax.Array, params: RealityParams):
        """The action the servos and the base execute, and the actuation effects' memory."""
        action = jnp.asarray(action, jnp.float32)
        cleaned, _ = clean_action(action)
        executed, act = actuation.actuate(
            params.effects, state.actuation, cleaned, self.control_dt, params.env.max_pull
        )
        # non-finite entries still reach the base env, which counts them (info["nan_action"])
        return jnp.where(jnp.isfinite(action), executed, action), act

    def _sense(self, state, executed, act, env_state, reward, terminated, truncated, info, params):
        """The sensed observation after the nominal step, and the auto-reset of the effects."""
        fx = params.effects
        sensed, chips, sense = sensing.sense_step(
            fx, state.sense, info["imu_raw"], info["imu_orientations"], self.sample_dt
        )
        obs_before = sensed.reshape(-1).astype(jnp.float32)
        end = terminated | truncated
        # after an auto-reset the effects' memories restart at the new episode's rest
        r_sensed, r_act, r_sense = self._init_effects(env_state, fx)
        new = RealityState(env=env_state, actuation=act, sense=sense)
        fresh = RealityState(env=env_state, actuation=r_act, sense=r_sense)
        out_state = jax.tree.map(lambda a, b: jnp.where(end, a, b), fresh, new)
        obs = jnp.where(end, r_sensed.reshape(-1).astype(jnp.float32), obs_before)
        true_last = info["imu_orientations"][-1]
        info = dict(info)
        info.update(
            terminal_obs=obs_before,
            obs_true=true_last.reshape(-1).astype(jnp.float32),
            imu_raw_true=info["imu_raw"],
            imu_orientations_true=info["imu_orientations"],
            imu_raw=chips.astype(jnp.float32),
            executed_action=executed.astype(jnp.float32),
            base_target=env_state.base.target.astype(jnp.float32),
        )
        del info["imu_orientations"]
        return obs, out_state, reward, terminated, truncated, info


@struct.dataclass
class Placement:
    """Where a trial's object stands: xy (2,) m, yaw () rad; far away when a log has none."""

    xy: jax.Array
    yaw: jax.Array


def no_object() -> Placement:
    """A placement out of the arm's reach (replaying a log that records no object)."""
    return Placement(xy=jnp.full((2,), FAR_AWAY, jnp.float32), yaw=jnp.zeros((), jnp.float32))


def place_object(state: RealityState, placement: Placement) -> RealityState:
    """The state with its object moved to a placement, at rest on the ground."""
    env_state = state.env
    obj = objects.place(env_state.body, placement.xy, placement.yaw, env_state.obj.height0)
    return state.replace(env=env_state.replace(obj=obj))


def _step_record(obs: jax.Array, info: dict) -> dict:
    """What a trial keeps of one step (one env, or a leading env axis on everything)."""
    return {
        "obs": obs,
        "orientations": info["imu_orientations_true"],
        "raw_true": info["imu_raw_true"],
        "imu_raw": info["imu_raw"],
        "base_target": info["base_target"],
        "contact": jnp.any(info["contact"], axis=-1),  # any element touching
        "blowup": info["blowup"],
    }


def rollout(
    env: RealityEnv,
    params: RealityParams,
    actions: jax.Array,
    placement: Placement,
    key: jax.Array,
) -> dict:
    """One open-loop trial: reset, place the object, then the logged actions in turn.

    The trial must end before the episode does (no auto-reset inside: K < episode_steps).

    Args:
      env: the reality model; params: its RealityParams.
      actions: (K, 4) in [-1, 1]; placement: the object's; key: the reset key.
    Returns:
      dict of arrays: `obs` (K, 36) the sensed observation before each action (the first at
      rest), `obs_end` (36,) after the last; `r0` (4, 3, 3) exact orientations at rest;
      `orientations` (K, S, 4, 3, 3) and `raw_true` (K, S, 4, 6) the exact streams; `imu_raw`
      (K, S, 4, 6) what the chips read; `base_target` (K, 3); `contact` (K,) bool any element
      touching the object in that step; `blowup` (K,) bool.
    """
    obs0, state = env.reset(key, params)
    state = place_object(state, placement)
    r0 = imu.orientations(state.env.rod, env.imu_elements)

    def step(st, a):
        obs, st, _, _, _, info = env.step(key, st, a, params)
        return st, _step_record(obs, info)

    _, out = jax.lax.scan(jax.checkpoint(step), state, actions)
    out["obs_end"] = out["obs"][-1]
    out["obs"] = jnp.concatenate([obs0[None], out["obs"][:-1]], axis=0)
    out["r0"] = r0
    return out


_COMPILED: dict = {}


def batched_rollout(
    env: RealityEnv,
    effects: EffectParams,
    actions: jax.Array,
    placements: Placement,
    keys: jax.Array,
    resettle: bool = True,
    kernel: str = "auto",
) -> dict:
    """N open-loop trials at once, each with its own effects (jit-compiled, cached per env).

    Args:
      effects: EffectParams with a leading batch axis N on every leaf (`stack_effects`).
      actions: (N, K, 4); placements: Placement with leaves (N, 2) and (N,); keys: (N, 2).
      resettle: re-settle the rest when a body effect is on (static).
      kernel: what runs the nominal env's substeps (`BlindGraspEnv.step_batch`; static).
    Returns:
      the dict of `rollout` with a leading axis N on every array.
    """
    sig = (env.base_env, resettle, kernel)
    if sig not in _COMPILED:

        def run(fx, acts, place, key):
            params = jax.vmap(lambda f: env.make_params(f, resettle=resettle))(fx)
            return rollout_batch(env, params, acts, place, key, kernel)

        _COMPILED[sig] = fast_jit(run)
    return _COMPILED[sig](effects, actions, placements, keys)


def rollout_batch(
    env: RealityEnv,
    params: RealityParams,
    actions: jax.Array,
    placements: Placement,
    keys: jax.Array,
    kernel: str = "auto",
) -> dict:
    """`rollout` for N trials at once, stepping them together (`RealityEnv.step_batch`).

    The same results as `jax.vmap(rollout)` to float round-off, with the nominal env's rod in
    its fast batch-minor layout.

    Args:
      params: RealityParams with a leading axis N; actions (N, K, 4); placements: leaves
        (N, 2) and (N,); keys (N, 2); kernel: as `BlindGraspEnv.step_batch` (static).
    Returns:
      the dict of `rollout` with a leading axis N on every array.
    """
    obs0, state = jax.vmap(env.reset)(keys, params)
    state = jax.vmap(place_object)(state, placements)
    r0 = jax.vmap(lambda st: imu.orientations(st.env.rod, env.imu_elements))(state)

    def step(st, a):
        obs, st, _, _, _, info = env.step_batch(keys, st, a, params, 0, kernel)
        return st, _step_record(obs, info)

    _, out = jax.lax.scan(jax.checkpoint(step), state, jnp.swapaxes(actions, 0, 1))
    out = jax.tree.map(lambda a: jnp.swapaxes(a, 0, 1), out)  # trial axis first
    out["obs_end"] = out["obs"][:, -1]
    out["obs"] = jnp.concatenate([obs0[:, None], out["obs"][:, :-1]], axis=1)
    out["r0"] = r0
    return out


def stack_effects(items: list[EffectParams]) -> EffectParams:
    """A batch of EffectParams (leading axis) from a list."""
    return jax.tree.map(lambda *xs: jnp.stack(xs), *items)


def nominal_env(base_env: BlindGraspEnv) -> RealityEnv:
    """The reality model with no effect (the nominal simulator with raw IMU samples)."""
    return RealityEnv(base_env, EffectSet())


__all__ = [
    "FAR_AWAY",
    "Placement",
    "RealityEnv",
    "RealityParams",
    "RealityState",
    "batched_rollout",
    "no_object",
    "nominal_effects",
    "nominal_env",
    "place_object",
    "rollout",
    "rollout_batch",
    "stack_effects",
    "with_raw",
]
