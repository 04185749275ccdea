"""The blind-grasp task: a tendon-driven soft arm on a moving base, a rigid object on the floor.

Follows docs/env_contract.md (gymnax style): a stateless `BlindGraspEnv` with pure
`reset(key, params) -> (obs, state)` and
`step(key, state, action, params) -> (obs, state, reward, terminated, truncated, info)`,
jit- and vmap-able, auto-resetting, with every number the physics uses in `EnvParams` (so a
vmap over params randomises the domain) and sizes, rates and the object's shape static in the
env object.

One control step (1 / control_hz seconds) holds the action and runs `substeps` rod substeps,
in `samples_per_step` chunks. The object's contact force on each element is accumulated over
every substep (mean and largest: an element is "in contact" for the step if it was touched at
any substep); coverage and the hold's lift are sampled at the end of each chunk, wrap and tilt
at the end of the step. A chunk is one `rod.advance_coupled`: the rod and the env's
subsystem (base, servos, tendons, object) step together, and a substep, in order, is

    servos -> tendon loads and the ground's push (on the rod's midpoint configuration) ->
    object parts as cylinders (midpoint pose) -> rod kick (elastic, gravity, tendons, ground,
    object contact) -> object velocity from the rod's reaction and the ground -> object pose
    -> base PID (its velocity moves the clamp over the next substep) -> rod drift

The tendon loads are evaluated at the substep's midpoint configuration, as the rod's own forces
are: evaluated at the start instead, a stiff tendon (k = 1e4 N/m) pumps energy into the arm's
axial mode at a rate ~ omega^2 dt / 2, faster than the damping removes it. The rod's merged
drifts, and its blow-up test once a chunk, are why the env keeps most of the bare rod's speed.
`step_batch(..., kernel="native")` runs each chunk through a fused CPU kernel instead
(jaxiil.arm.native: the same substep, term for term, in C++; the XLA path stays the default
and the reference).

An episode: `task_steps` control steps in which the policy moves the base target in x, y
(velocity commands) and pulls the tendons; then the lift test (`lift_steps`): the base target
rises by lift_height over lift_time and holds for hold_time, the policy's tendon commands
still applied and its base commands ignored. Success: the object's centre of mass rose by at
least lift_height / 2 at every sample of the hold (and at the end). The episode then
terminates (`terminated`); a blown-up simulation is reset with `truncated` and reward 0.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from jaxiil import rod
from jaxiil.arm import base as base_mod
from jaxiil.arm import coverage, imu, interaction, objects, rewards, tendons
from jaxiil.arm.config import ArmEnvConfig, _as_range
from jaxiil.arm.privileged import PRIVILEGED_SIZE, privileged_features
from jaxiil.rod import contact as rod_contact
from jaxiil.rod import math as rm
from jaxiil.rod.types import RodParams, RodState

KNOCK_COS = math.cos(math.radians(45.0))  # tilted beyond 45 degrees: knocked over
WRAP_MARGIN = 0.01  # m beyond arm + object radius still counted as wrapping
PLACEMENT_TRIES = 16  # candidates drawn per reset; the first clear of the hanging arm is used
ARM_GROUND_FRICTION = 0.5
# envs a batched step runs at once (`step_batch`): on the 2-core Xeon the batch-minor step ran
# 4.3e5 env-substeps/s at B = 256 but 3.0e5 at B = 1024 in one block, its arrays (~0.25 MB
# each at 1024) no longer fitting the cache
ENV_BLOCK = 256
SETTLE_DAMPING = 20.0  # 1/s while the cached rest state settles (about critical for mode 1)


@struct.dataclass
class Ranges:
    """Randomised quantities as [lo, hi] pairs, each (2,); drawn uniformly per env at reset."""

    youngs_modulus: jax.Array
    damping: jax.Array
    tendon_stiffness: jax.Array
    object_radius: jax.Array
    object_height: jax.Array
    object_mass: jax.Array
    object_friction: jax.Array
    ground_friction: jax.Array


@struct.dataclass
class EnvParams:
    """Every number of the task (a pytree: vmap over it for per-env physics).

    Attributes:
      ranges: the randomised quantities.
      rod_unit: the arm with E = 1 Pa (stiffnesses scale with the drawn E), a RodParams.
      rest_rod: the cached rest state (hanging, settled), a RodState.
      tendon_offsets: (2, 3, n) material offsets; tendon_anchors: (2, 3) base-frame offsets.
      tendon_rest_length: natural tendon lengths (path at rest + slack), (2,) m.
      tendon_friction: capstan coefficient mu of each tendon's channel, (2,) (0: frictionless);
        tendon_friction_length: spool travel that reverses the friction, () m (tendons.py).
      max_pull, spool_speed: servo range (m) and speed (m/s), ().
      tendon_stall_tension: the most tension a servo's torque holds, () N (inf: no limit).
      kp, ki, kd: base PID gains, ().
      workspace_lo, workspace_hi: base x, y bounds, (2,) each; base_speed: m/s at |a| = 1.
      base_start: (3,) start position of the base; base_directors: (3, 3) its frame.
      region_lo, region_hi: object placement bounds, (2,) each; clearance: m from the arm.
      lift_height: m; contact_threshold: N per element counting as contact; encounter_force:
        N of a step's mean force on an element that starts the encounter (0: the first contact).
      contact: the rod's penalty contact constants.
      gravity: (3,) m/s^2.
      weights: reward weights.
    """

    ranges: Ranges
    rod_unit: RodParams
    rest_rod: RodState
    tendon_offsets: jax.Array
    tendon_anchors: jax.Array
    tendon_rest_length: jax.Array
    tendon_friction: jax.Array
    tendon_friction_length: jax.Array
    max_pull: jax.Array
    spool_speed: jax.Array
    tendon_stall_tension: jax.Array
    kp: jax.Array
    ki: jax.Array
    kd: jax.Array
    workspace_lo: jax.Array
    workspace_hi: jax.Array
    base_speed: jax.Array
    base_start: jax.Array
    base_directors: jax.Array
    region_lo: jax.Array
    region_hi: jax.Array
    clearance: jax.Array
    lift_height: jax.Array
    contact_threshold: jax.Array
    encounter_force: jax.Array
    contact: rod.ContactParams
    gravity: jax.Array
    weights: rewards.RewardWeights


@struct.dataclass
class Drawn:
    """The values drawn from the ranges for this episode, each ()."""

    youngs_modulus: jax.Array
    damping: jax.Array
    tendon_stiffness: jax.Array


@struct.dataclass
class EnvState:
    """State of one environment.

    Attributes:
      rod: the arm; base: base and PID; spool: reeled-in tendon lengths (2,) m;
      spool_target: (2,) m; tension: last tendon tensions (2,) N (servo end).
      channel: how each tendon slides in its channel (`tendons.ChannelState`: sigma and slide
        (2, n), hold (2,)), the state of channel friction.
      obj: the object's pose and velocity; body: its sampled geometry and mass.
      drawn: the episode's randomised physics.
      step: control steps done in this episode, () int32.
      visited: coverage grid, (cells^2,) bool.
      encounter: touched yet, () bool; encounter_time: s (-1 before); encounter_location:
        arc-length fraction of the first contact (-1 before).
      contact_prev: (n,) bool elements in contact at the previous step.
      best_enclosure: best wrap so far, turns; knocked: the object has fallen over.
      hold_min_rise: lowest rise of the object during the hold, m (inf before).
      lift_height0: base z at the start of the lift, m.
    """

    rod: RodState
    base: base_mod.BaseState
    spool: jax.Array
    spool_target: jax.Array
    tension: jax.Array
    channel: tendons.ChannelState
    obj: objects.ObjectState
    body: objects.ObjectBody
    drawn: Drawn
    step: jax.Array
    visited: jax.Array
    encounter: jax.Array
    encounter_time: jax.Array
    encounter_location: jax.Array
    contact_prev: jax.Array
    best_enclosure: jax.Array
    knocked: jax.Array
    hold_min_rise: jax.Array


class _Acc(struct.PyTreeNode):
    """Running sums over a control step's substeps.

    v_sum (3,), v_sq (): tip velocity relative to the base and its square;
    f_sum, f_max (n,): the object's contact force on each element, summed and largest, N.
    """

    v_sum: jax.Array
    v_sq: jax.Array
    f_sum: jax.Array
    f_max: jax.Array


class _Coupled(struct.PyTreeNode):
    """What steps along with the rod inside a chunk (`rod.advance_coupled`'s aux).

    base: the base at the substep's start; base_next: the PID's output for the substep (its
    velocity moves the clamp over it); spool, tension, channel: as in EnvState; obj: the
    object (at its midpoint pose between couple and react); acc: the running sums.
    """

    base: base_mod.BaseState
    base_next: base_mod.BaseState
    spool: jax.Array
    tension: jax.Array
    channel: tendons.ChannelState
    obj: objects.ObjectState
    acc: _Acc


class _Held(struct.PyTreeNode):
    """What a chunk's substeps read but do not change (from EnvState, after `_prepare`).

    spool_target (2,) m; tendon_stiffness () N/m (the episode's draw); body: the object.
    """

    spool_target: jax.Array
    tendon_stiffness: jax.Array
    body: objects.ObjectBody


def _held(state: EnvState) -> _Held:
    return _Held(state.spool_target, state.drawn.tendon_stiffness, state.body)


def clean_action(action: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Non-finite entries replaced by 0 (and counted), the rest clipped to [-1, 1]."""
    finite = jnp.isfinite(action)
    return jnp.clip(jnp.where(finite, action, 0.0), -1.0, 1.0), jnp.sum(~finite).astype(jnp.int32)


def _draw(key, ranges: Ranges) -> dict:
    leaves = {name: getattr(ranges, name) for name in Ranges.__dataclass_fields__}
    keys = jax.random.split(key, len(leaves))
    return {
        name: lohi[0] + jax.random.uniform(k) * (lohi[1] - lohi[0])
        for (name, lohi), k in zip(leaves.items(), keys, strict=True)
    }


def _rod_params(params: EnvParams, drawn: Drawn) -> RodParams:
    unit = params.rod_unit
    return unit.replace(
        shear_stiffness=unit.shear_stiffness * drawn.youngs_modulus,
        bend_stiffness=unit.bend_stiffness * drawn.youngs_modulus,
        damping=drawn.damping,
    )


def _ground() -> rod.Planes:
    return rod.Planes(
        point=jnp.zeros((3, 1)),
        normal=jnp.array([[0.0], [0.0], [1.0]]),
        friction=jnp.array([ARM_GROUND_FRICTION]),
    )


def _cylinders(body: objects.ObjectBody, obj: objects.ObjectState) -> rod.Cylinders:
    """The object's parts as the rod's cylinders ((3, k, *B) arrays, k parts)."""
    centre, axis, velocity, omega = objects.world_cylinders(body, obj)
    return rod.Cylinders(
        center=centre,
        axis=axis,
        radius=body.parts.radius,
        half_length=body.parts.half_length,
        friction=jnp.broadcast_to(body.friction[None], body.parts.radius.shape),
        velocity=velocity,
        omega=omega,
    )


@dataclass(frozen=True)
class BlindGraspEnv:
    """The blind-grasp env built from an `ArmEnvConfig` (static sizes and rates)."""

    config: ArmEnvConfig

    # ---- static sizes -------------------------------------------------------------------
    @property
    def observation_size(self) -> int:
        """36 (four IMU rotation matrices), 37 with `sensors.phase_oracle` (the phase last)."""
        return imu.OBS_SIZE + int(self.config.sensors.phase_oracle)

    @property
    def action_size(self) -> int:
        return 4

    @property
    def control_hz(self) -> float:
        """The policy's rate: run directories and exported policies record it (the deploy
        program notes a trial run at another rate)."""
        return float(self.config.task.control_hz)

    @property
    def privileged_size(self) -> int:
        """Length of info["privileged"]: the critics' view of the true state."""
        return PRIVILEGED_SIZE

    @property
    def n_elem(self) -> int:
        return self.config.arm.n_elem

    @property
    def imu_elements(self) -> tuple[int, ...]:
        return imu.sensor_elements(self.config.sensors.imu_fractions, self.n_elem)

    @property
    def dt(self) -> float:
        return self.config.task.dt

    @property
    def default_params(self) -> EnvParams:
        return _default_params(self.config)

    # ---- reset ---------------------------------------------------------------------------
    def reset(self, key: jax.Array, params: EnvParams) -> tuple[jax.Array, EnvState]:
        """A new episode: the arm hanging at rest (cached), the object at a sampled place.

        Args:
          key: PRNG key of this env (same key, same episode).
          params: EnvParams (one env's; vmap both for a batch).
        Returns:
          (observation (36,) float32, state).
        """
        cfg = self.config
        k_draw, k_xy, k_yaw = jax.random.split(key, 3)
        d = _draw(k_draw, params.ranges)
        body, com_h = objects.make_body(
            cfg.object.shape,
            d["object_radius"],
            d["object_height"],
            d["object_mass"],
            d["object_friction"],
            d["ground_friction"],
        )
        # uniform in the region among the candidates clear of the hanging arm (rejection)
        u = jax.random.uniform(k_xy, (PLACEMENT_TRIES, 2))
        xy = params.region_lo + u * (params.region_hi - params.region_lo)
        gap = jnp.linalg.norm(xy - params.base_start[:2], axis=1)
        need = objects.footprint_radius(body) + cfg.arm.radius + params.clearance
        ok = gap >= need
        pick = jnp.where(jnp.any(ok), jnp.argmax(ok), jnp.argmax(gap))
        yaw = jax.random.uniform(k_yaw, (), minval=0.0, maxval=2.0 * math.pi)
        obj = objects.place(body, xy[pick], yaw, com_h)
        gains = base_mod.PIDGains(params.kp, params.ki, params.kd)
        b = base_mod.base_at(params.base_start, gains)
        rod_state = params.rest_rod
        origin, size = self._grid(params)
        visited, _ = coverage.visit(
            jnp.zeros(cfg.coverage.cells**2, bool),
            rod_state.x[:2],
            origin,
            size,
            cfg.coverage.cells,
        )
        n = self.n_elem
        state = EnvState(
            rod=rod_state,
            base=b,
            spool=jnp.zeros(2),
            spool_target=jnp.zeros(2),
            tension=jnp.zeros(2),
            channel=tendons.fresh_channel(
                rod_state,
                params.tendon_offsets,
                params.tendon_anchors,
                b.position,
                params.base_directors,
                jnp.zeros(2),
                params.tendon_rest_length,
                d["tendon_stiffness"],
            ),
            obj=obj,
            body=body,
            drawn=Drawn(
                youngs_modulus=d["youngs_modulus"],
                damping=d["damping"],
                tendon_stiffness=d["tendon_stiffness"],
            ),
            step=jnp.zeros((), jnp.int32),
            visited=visited,
            encounter=jnp.zeros((), bool),
            encounter_time=-jnp.ones(()),
            encounter_location=-jnp.ones(()),
            contact_prev=jnp.zeros(n, bool),
            best_enclosure=jnp.zeros(()),
            knocked=jnp.zeros((), bool),
            hold_min_rise=jnp.full((), jnp.inf),
        )
        # strong dtypes, so the state step returns has the same types (no retrace)
        state = jax.tree.map(lambda x: jnp.asarray(x, dtype=x.dtype), state)
        return self._observe(rod_state, state.encounter), state

    def _observe(self, rod_state, encounter) -> jax.Array:
        """The observation (observation_size,): the IMUs, then the phase with the oracle."""
        obs = imu.observation(rod_state, self.imu_elements)
        if self.config.sensors.phase_oracle:
            obs = jnp.concatenate([obs, encounter.astype(obs.dtype)[None]])
        return obs

    def _grid(self, params: EnvParams):
        return coverage.grid_geometry(
            params.workspace_lo,
            params.workspace_hi,
            self.config.coverage.margin,
            self.config.coverage.cells,
        )

    # ---- physics -------------------------------------------------------------------------
    def _coupling(self, params: EnvParams, rod_params: RodParams, held: _Held):
        """The env's side of `rod.advance_coupled`: base, servos, tendons, ground, object.

        Per substep, in order: (couple) servos -> tendon loads and the ground's push on the
        rod's midpoint configuration -> object parts as cylinders at the object's midpoint
        pose; the rod kicks; (react) object velocity from the rod's reaction and the ground ->
        object pose -> running sums -> the base's PID for the next substep.

        Returns (couple, react, pose_mid, first): the two hooks of `rod.advance_coupled`, the
        clamp's midpoint pose from (base, PID output), and the PID output for a chunk's first
        substep. The carried `_Coupled` holds the base at the substep's start and the PID's
        output for it. Every array may carry trailing batch axes (see `_chunk`).
        """
        dt = self.dt
        half = 0.5 * dt
        gains = base_mod.PIDGains(params.kp, params.ki, params.kd)

        def pose_at(position, velocity):
            return rod.BasePose(
                position=position,
                directors=params.base_directors,
                velocity=velocity,
                omega=jnp.zeros_like(velocity),
            )

        def pose_mid(b_old, b_new):
            return pose_at(b_old.position + half * b_new.velocity, b_new.velocity)

        def servo(c: _Coupled):
            """The clamp's midpoint pose and the spools of a substep."""
            pose = pose_mid(c.base, c.base_next)
            spool = tendons.servo_step(c.spool, held.spool_target, params.spool_speed, dt)
            return pose, spool

        def object_mid(c: _Coupled):
            """The object at its midpoint pose, and its parts as the rod's cylinders."""
            obj_mid = objects.half_kinematic(c.obj, half)
            return obj_mid, _cylinders(held.body, obj_mid)

        def couple(mid: RodState, c: _Coupled):
            pose, spool = servo(c)
            tension, channel, f, tq, ground = _arm_loads(
                params, rod_params, held.tendon_stiffness, mid, pose, spool, c.channel, dt
            )
            obj_mid, cylinders = object_mid(c)
            scene = _scene(rod_params, dt, pose, ground, f, tq, cylinders, params.contact)
            return scene, c.replace(spool=spool, tension=tension, channel=channel, obj=obj_mid)

        def react(c: _Coupled, kicked: RodState, info):
            obj_mid = c.obj
            with jax.named_scope("object"):
                f_arm, t_arm = objects.arm_wrench(held.body, obj_mid, *info.cylinder_reaction)
                f_gr, t_gr = objects.ground_wrench(held.body, obj_mid, dt)
                obj = objects.dynamic(
                    held.body, obj_mid, f_arm + f_gr, t_arm + t_gr, params.gravity, dt
                )
                obj = objects.half_kinematic(obj, half)
            b_new = c.base_next
            # the kick set the velocities of the whole substep (position Verlet)
            v_rel = kicked.v[:, -1] - b_new.velocity
            # safe_norm: no contact is a zero force, where the plain norm's gradient is NaN
            # (and NaN times zero poisons every gradient through the rollout)
            f_obj = rm.safe_norm(info.contact_forces)
            acc = _Acc(
                v_sum=c.acc.v_sum + v_rel,
                v_sq=c.acc.v_sq + rm.dot(v_rel, v_rel),
                f_sum=c.acc.f_sum + f_obj,
                f_max=jnp.maximum(c.acc.f_max, f_obj),
            )
            pose_end = pose_at(c.base.position + dt * b_new.velocity, b_new.velocity)
            b_after = base_mod.pid_step(b_new, gains, dt)  # the PID of the next substep
            c = c.replace(base=b_new, base_next=b_after, obj=obj, acc=acc)
            return c, pose_mid(b_new, b_after), pose_end

        def first(base):
            """The PID's output for a chunk's first substep."""
            return base_mod.pid_step(base, gains, dt)

        return couple, react, pose_mid, first

    def _sample(self, params, rod_params, state: EnvState, in_hold, visited):
        """Privileged measures at the end of a chunk."""
        cfg = self.config
        origin, size = self._grid(params)
        visited, _ = coverage.visit(visited, state.rod.x[:2], origin, size, cfg.coverage.cells)
        rise = state.obj.position[2] - state.obj.height0
        hold_min = jnp.where(in_hold, jnp.minimum(state.hold_min_rise, rise), state.hold_min_rise)
        return state.replace(hold_min_rise=hold_min), visited

    def _prepare(self, params: EnvParams, state: EnvState, action: jax.Array):
        """The control step's targets set from the action (per env).

        Returns (state with the base and spool targets set, the episode's RodParams, whether
        the lift test's hold has begun)."""
        task = self.config.task
        rod_params = _rod_params(params, state.drawn)
        lifting = state.step >= task.task_steps
        rise_steps = max(int(round(task.lift_time * task.control_hz)), 1)
        k_lift = state.step - task.task_steps + 1
        target = base_mod.move_target(
            state.base.target,
            action[2:],
            params.base_speed,
            task.control_dt,
            params.workspace_lo,
            params.workspace_hi,
        )
        lift_z = params.base_start[2] + params.lift_height * jnp.clip(k_lift / rise_steps, 0.0, 1.0)
        target = jnp.where(lifting, jnp.concatenate([state.base.target[:2], lift_z[None]]), target)
        state = state.replace(
            base=state.base.replace(target=target),
            spool_target=tendons.spool_target(action[:2], params.max_pull),
        )
        return state, rod_params, k_lift >= rise_steps

    @property
    def chunk_substeps(self) -> int:
        """Rod substeps per chunk (between two samples of the privileged measures)."""
        task = self.config.task
        return task.substeps // task.samples_per_step

    def _chunk(self, params, rod_params, held: _Held, rod_start: RodState, c0: _Coupled):
        """One chunk on the XLA path: `rod.advance_coupled` with `_coupling`'s hooks.

        Per env, these are one env's arrays. In a batch (`_control_step` with batch True) every
        array is batch-minor (env axis last), the layout the rod's kernels are written for and
        several times faster on CPU than the same code under vmap: every function a substep
        calls (rod, tendons, ground, object, PID) is written for trailing batch axes, so
        nothing is vmapped inside the substeps; shared params carry a trailing axis of one
        that broadcasts over the batch. `jaxiil.arm.native.chunk` computes the same with the
        fused kernel (and differentiates this).

        Returns (the rod at the chunk's end, the carried `_Coupled` at its end).
        """
        couple, react, pose_mid, first = self._coupling(params, rod_params, held)
        base_next = first(c0.base)  # the PID's output for the chunk's first substep
        return rod.advance_coupled(
            rod_start,
            c0.replace(base_next=base_next),
            pose_mid(c0.base, base_next),
            self.chunk_substeps,
            self.dt,
            couple,
            react,
        )

    def _control_step(
        self,
        params: EnvParams,
        state: EnvState,
        action: jax.Array,
        batch: bool = False,
        params_axis: int | None = None,
        kernel: str = "xla",
    ):
        """The physics of one control step: `samples_per_step` chunks of coupled substeps.

        Per env, or (batch True) for a batch with a leading env axis on state and action, and
        on params when params_axis is 0 (None: one EnvParams shared by all envs). kernel
        "native" (batch only) runs each chunk through the fused kernel, "xla" through `_chunk`.
        """
        cfg = self.config
        task = cfg.task
        chunk = self.chunk_substeps
        pa = params_axis

        def each(fn, in_axes, out_axes=0):
            """fn per env: itself, or vmapped over the batch's env axis."""
            return jax.vmap(fn, in_axes=in_axes, out_axes=out_axes) if batch else fn

        state, rod_params, in_hold = each(self._prepare, (pa, 0, 0))(params, state, action)
        chunk_params, chunk_rod, held = params, rod_params, _held(state)
        if batch:  # the chunks run batch-minor (see `_chunk`)
            chunk_params = _to_minor(params) if pa == 0 else _shared_minor(params)
            chunk_rod, held = _to_minor(rod_params), _to_minor(held)
        if kernel == "native":
            from jaxiil.arm import native

            run = functools.partial(native.chunk, self)
        else:
            run = self._chunk

        # only the fields a substep changes are carried through the scans; the rest (the
        # object's geometry, the drawn physics, the targets) are loop constants, which keeps
        # the per-iteration copies small
        def with_dyn(dyn, **extra):
            rod_s, base_s, spool, tension, channel, obj = dyn
            return state.replace(
                rod=rod_s,
                base=base_s,
                spool=spool,
                tension=tension,
                channel=channel,
                obj=obj,
                **extra,
            )

        def chips(p, rod_start, rod_end):
            # what the chips read over this sample period: the mean acceleration over it (as
            # an accelerometer's output filter averages) and the rate at its end
            return (
                imu.measurements(rod_start, rod_end, chunk * task.dt, p.gravity, self.imu_elements),
                imu.orientations(rod_end, self.imu_elements),
            )

        # in a batch the carried physics (rod, base, servos, object, sums) stay batch-minor
        # from the first chunk to the last: the privileged samples between chunks read only
        # the rod's positions and the object's height (the transposes of the rest are dead
        # code), so the full layout change happens once a control step, not at every chunk
        major = _to_major if batch else (lambda tree: tree)

        def run_chunk(carry, _):
            dyn, acc, visited, hold = carry
            rod_start, base_s, spool, tension, channel, obj = dyn
            c0 = _Coupled(
                base=base_s,
                base_next=base_s,  # set below, from the PID
                spool=spool,
                tension=tension,
                channel=channel,
                obj=obj,
                acc=acc,
            )
            with jax.named_scope("rod"):
                rod_end, c = run(chunk_params, chunk_rod, held, rod_start, c0)
            dyn = (rod_end, c.base, c.spool, c.tension, c.channel, c.obj)
            st, visited = each(self._sample, (pa, 0, 0, 0, 0))(
                params, rod_params, with_dyn(major(dyn), hold_min_rise=hold), in_hold, visited
            )
            raw = (
                each(chips, (pa, 0, 0))(params, major(rod_start), major(rod_end))
                if cfg.sensors.raw
                else None
            )
            return (dyn, c.acc, visited, st.hold_min_rise), raw

        zeros = jnp.zeros(state.visited.shape[:-1] + (self.n_elem,))
        lead = state.visited.shape[:-1]
        acc0 = _Acc(v_sum=jnp.zeros(lead + (3,)), v_sq=jnp.zeros(lead), f_sum=zeros, f_max=zeros)
        dyn0 = (state.rod, state.base, state.spool, state.tension, state.channel, state.obj)
        if batch:  # the chunks run batch-minor (see `_chunk`)
            dyn0, acc0 = _to_minor(dyn0), _to_minor(acc0)
        carry0 = (dyn0, acc0, state.visited, state.hold_min_rise)
        (dyn, acc, visited, hold), raw = jax.lax.scan(
            run_chunk, carry0, None, length=task.samples_per_step
        )
        dyn, acc = major(dyn), major(acc)
        if batch and raw is not None:
            raw = jax.tree.map(lambda a: jnp.swapaxes(a, 0, 1), raw)  # env axis first
        # (each chunk ends with a Newton step back to orthonormal directors, so the
        # observation stays a rotation; see rod.advance_coupled)
        state = with_dyn(dyn, hold_min_rise=hold)
        tip_osc = each(_tip_oscillation, (0, None))(acc, task.substeps)
        return state, visited, acc.f_sum / task.substeps, acc.f_max, tip_osc, raw

    # ---- step ----------------------------------------------------------------------------
    def step(self, key: jax.Array, state: EnvState, action: jax.Array, params: EnvParams):
        """One control step, auto-resetting at the end of an episode or on a blow-up.

        Args:
          key: PRNG key of this env for this step (used only by an auto-reset).
          state: EnvState; action: (4,) in [-1, 1]: tendon 1, tendon 2, base x, base y.
          params: EnvParams.
        Returns:
          (obs (36,) float32, state, reward () float32, terminated () bool,
           truncated () bool, info: the contract's keys plus the privileged measures).
        """
        if not isinstance(action, jax.core.Tracer):
            checked_action(action)  # outside jit a bad action is an error, not a silent zero
        action, n_bad = clean_action(jnp.asarray(action, jnp.float32))
        physics = self._control_step(params, state, action)
        return self._finish(key, state, n_bad, physics, params)

    def step_batch(
        self,
        keys: jax.Array,
        states: EnvState,
        actions: jax.Array,
        params: EnvParams,
        params_axis: int | None = None,
        block: int | None = None,
        kernel: str = "xla",
    ):
        """`step` for a batch of envs, with the rod in its fast batch-minor layout.

        The same results as `jax.vmap(step, in_axes=(0, 0, 0, params_axis))` (to float
        round-off), several times faster on CPU: under vmap the rod's kernels see the env
        axis first, here last (see `_chunk_hooks`). Everything outside the substeps (rewards,
        privileged measures, auto-reset) is the per-env code under vmap. A batch larger than
        `block` envs (default `ENV_BLOCK`) that it divides runs block after block
        (`lax.map`), so that a block's batch-minor arrays stay in the CPU's cache.

        Args:
          keys: (B, 2) PRNG keys; states: EnvState with a leading env axis; actions: (B, 4).
          params: EnvParams, shared by all envs (params_axis None) or with a leading env
            axis (params_axis 0, e.g. drawn per env).
          block: envs per block (None: `ENV_BLOCK` on the XLA path, the whole batch on the
            fused kernel).
          kernel: what runs the substeps (static): "xla" (the default and the reference: the
            JAX code, any backend), "native" (the fused CPU kernel `jaxiil.arm.native`, the same
            physics ~4x faster on CPU, to round-off; NativeUnavailable where it cannot be built
            or the backend is not the CPU) or "auto" (native where available, else xla).
            Reverse-mode gradients are the same either way (the kernel's are the XLA path's).
        Returns:
          `step`'s outputs, each with a leading env axis.
        """
        if params_axis not in (None, 0):
            raise ValueError(f"params_axis must be None or 0, got {params_axis!r}")
        kernel = resolve_kernel(kernel)
        if not isinstance(actions, jax.core.Tracer):
            checked_action(actions)
        b = actions.shape[0]
        if block is None:
            # the fused kernel keeps its own blocks of 16 envs in cache: splitting the batch
            # would only serialise the XLA glue around it (measured: 5 % slower at B = 1024)
            block = b if kernel == "native" else ENV_BLOCK
        block = int(block)
        if block < 1:
            raise ValueError(f"block must be >= 1, got {block}")
        if b <= block or b % block:
            return self._step_block(keys, states, actions, params, params_axis, kernel)
        n = b // block

        def split(tree):
            return jax.tree.map(lambda a: a.reshape((n, block) + a.shape[1:]), tree)

        def one(xs):
            k, s, a, p = xs
            return self._step_block(k, s, a, params if p is None else p, params_axis, kernel)

        per_env = split(params) if params_axis == 0 else None
        blocks = (split(keys), split(states), split(actions), per_env)
        out = jax.lax.map(one, blocks)
        return jax.tree.map(lambda a: a.reshape((b,) + a.shape[2:]), out)

    def _step_block(self, keys, states, actions, params, params_axis, kernel="xla"):
        """`step_batch` on one block of envs."""
        actions, n_bad = jax.vmap(clean_action)(jnp.asarray(actions, jnp.float32))
        physics = self._control_step(
            params, states, actions, batch=True, params_axis=params_axis, kernel=kernel
        )
        return jax.vmap(self._finish, in_axes=(0, 0, 0, 0, params_axis))(
            keys, states, n_bad, physics, params
        )

    def _finish(self, key, prev: EnvState, n_bad, physics, params: EnvParams):
        """Measures, rewards, termination and auto-reset after the physics of a step."""
        cfg = self.config
        task = cfg.task
        new, visited, force, force_max, tip_osc, raw = physics
        new_cells = jnp.sum(visited) - jnp.sum(prev.visited)
        t_end = (prev.step + 1).astype(jnp.float32) * task.control_dt
        # in contact: touched at any substep of the step; forces are the step's means
        contact = force_max > params.contact_threshold
        touching = jnp.any(contact)
        # the encounter (the phase) from a push held over the step where encounter_force > 0,
        # not a substep's peak: a graze peaks like a push, and only a push shows in the IMUs
        # (docs/arm.md, "When the encounter starts")
        pushed = jnp.any(force > params.encounter_force)
        meeting = jnp.where(params.encounter_force > 0.0, pushed, touching)
        first = meeting & ~prev.encounter
        encounter = prev.encounter | meeting
        location = jnp.where(
            first, interaction.first_contact_location(force_max), prev.encounter_location
        )
        enc_time = jnp.where(first, t_end, prev.encounter_time)
        axis = objects.wrap_axis_world(new.body, new.obj)
        reach = jnp.max(new.body.parts.radius) + cfg.arm.radius + WRAP_MARGIN
        extent = (
            jnp.max(jnp.abs(new.body.rim.T @ new.body.wrap_axis)) + cfg.arm.radius + WRAP_MARGIN
        )
        wrap = interaction.wrap_angle(new.rod.x, new.obj.position, axis, reach, extent)
        enclosure = jnp.abs(wrap) / (2.0 * math.pi)
        gain = jnp.maximum(enclosure - prev.best_enclosure, 0.0)
        tilt_cos = objects.tilt_cosine(new.obj)
        knocked_now = (tilt_cos < KNOCK_COS) & ~prev.knocked
        done = new.step + 1 >= task.episode_steps
        rise = new.obj.position[2] - new.obj.height0
        half_h = 0.5 * params.lift_height
        success = done & (rise >= half_h) & (new.hold_min_rise >= half_h)
        w = params.weights
        r_exp = rewards.exploration(w, new_cells, tip_osc, knocked_now, first)
        r_grasp = rewards.grasp(w, contact, prev.contact_prev, force, gain, knocked_now, success)
        blown = (
            new.rod.blown_up
            | ~jnp.all(jnp.isfinite(new.obj.position))
            | ~jnp.all(jnp.isfinite(new.obj.velocity))
        )
        new = new.replace(
            step=new.step + 1,
            visited=visited,
            encounter=encounter,
            encounter_time=enc_time,
            encounter_location=location,
            contact_prev=contact,
            best_enclosure=jnp.maximum(prev.best_enclosure, enclosure),
            knocked=prev.knocked | knocked_now,
        )
        reward = w.exploration_scale * r_exp + w.grasp_scale * r_grasp
        zero = jnp.zeros((), jnp.float32)
        reward = jnp.where(blown, zero, reward)
        r_exp = jnp.where(blown, zero, r_exp)
        r_grasp = jnp.where(blown, zero, r_grasp)
        terminated = done & ~blown
        truncated = blown
        obs_before = self._observe(new.rod, encounter)
        # the new episode's key is split from this step's (docs/env_contract.md)
        reset_obs, reset_state = self.reset(reset_key(key), params)
        end = terminated | truncated
        obs = jnp.where(end, reset_obs, obs_before)
        out_state = jax.tree.map(lambda a, b: jnp.where(end, a, b), reset_state, new)
        info = {
            "terminal_obs": obs_before,
            "phase": encounter.astype(jnp.int32),
            "reward_exploration": r_exp,
            "reward_grasp": r_grasp,
            "success": success & ~blown,
            "encounter": encounter,
            "coverage": coverage.fraction(visited),
            "blowup": blown,
            "nan_action": n_bad,
            # privileged extras (never in obs)
            "contact": contact,
            "contact_force": force.astype(jnp.float32),
            "encounter_time": enc_time.astype(jnp.float32),
            "encounter_location": location.astype(jnp.float32),
            "wrap_angle": wrap.astype(jnp.float32),
            "enclosure": enclosure.astype(jnp.float32),
            "tip_oscillation": tip_osc.astype(jnp.float32),
            "object_rise": rise.astype(jnp.float32),
            "object_tilt_cos": tilt_cos.astype(jnp.float32),
            "knocked_over": new.knocked,
            "lift_phase": prev.step >= task.task_steps,
            "tension": new.tension.astype(jnp.float32),
            "base_position": new.base.position.astype(jnp.float32),
            "object_position": new.obj.position.astype(jnp.float32),
            "episode_step": new.step,
            # the critics' privileged features before and after the step (jaxiil.arm.privileged)
            "privileged": privileged_features(prev, task.episode_steps, params.lift_height),
            "next_privileged": privileged_features(new, task.episode_steps, params.lift_height),
        }
        if raw is not None:
            # the IMU chips at every sample of the step (sensors.raw): times from the episode's
            # start, readings (accelerometer m/s^2, gyroscope rad/s, sensor frame), orientations
            samples = task.samples_per_step
            frac = jnp.arange(1, samples + 1, dtype=jnp.float32) / samples
            info["imu_t"] = (prev.step.astype(jnp.float32) + frac) * task.control_dt
            info["imu_raw"] = raw[0].astype(jnp.float32)
            info["imu_orientations"] = raw[1].astype(jnp.float32)
        return obs, out_state, reward.astype(jnp.float32), terminated, truncated, info


def _arm_loads(params: EnvParams, rod_params: RodParams, stiffness, mid, pose, spool, channel, dt):
    """The tendons' tensions, channel state and loads and the ground's push on the rod at `mid`.

    Written on the rod's layout, so one env (arrays as in EnvParams) and a batch (every array
    with a trailing env axis, or one of size 1 that broadcasts) run the same code.

    Returns (tensions (2, *B) N, the channel after the substep (`tendons.ChannelState`), element
    forces (3, n, *B), element torques (3, n, *B), the ground's ContactResult).
    """
    with jax.named_scope("tendons"):
        friction = tendons.Friction(
            mu=params.tendon_friction, length=params.tendon_friction_length, channel=channel
        )
        tension, f, tq, channel = tendons.drive(
            mid,
            params.tendon_offsets,
            params.tendon_anchors,
            pose.position,
            params.base_directors,
            params.tendon_rest_length,
            spool,
            stiffness,
            friction,
            params.tendon_stall_tension,
        )
    with jax.named_scope("ground"):
        # the ground's push on the arm, passed as a load: the rod's contact_forces then hold
        # the object's forces alone, every substep (brief knocks are not missed)
        ground = _ground()
        if mid.x.ndim > 2:  # a batch-minor batch: the plane broadcasts over it
            ground = _shared_minor(ground)
        ground = rod_contact.plane_contact(rod_params, mid, ground, params.contact, dt)
    return tension, channel, f, tq, ground


def _scene(rod_params, dt, pose, ground, forces, torques, cylinders, contact) -> rod.Scene:
    """A substep's rod scene: the clamp's pose, the loads and the object's parts."""
    return rod.Scene(
        params=rod_params,
        dt=jnp.asarray(dt),
        base=pose,
        loads=rod.Loads(
            node_forces=ground.node_forces, element_forces=forces, element_torques=torques
        ),
        cylinders=cylinders,
        contact=contact,
    )


def _tip_oscillation(acc: _Acc, substeps: int) -> jax.Array:
    """RMS of the tip's velocity about its mean over the step, () m/s."""
    mean_v = acc.v_sum / substeps
    var = acc.v_sq / substeps - jnp.dot(mean_v, mean_v)
    positive = var > 0.0
    return jnp.where(positive, jnp.sqrt(jnp.where(positive, var, 1.0)), 0.0)


def _to_minor(tree):
    """Leading env axis moved last on every leaf (the rod's batch-minor layout)."""
    return jax.tree.map(lambda a: jnp.moveaxis(a, 0, -1), tree)


def _shared_minor(tree):
    """One env's arrays with a trailing axis of one, broadcasting over a batch-minor batch."""
    return jax.tree.map(lambda a: a[..., None], tree)


def _to_major(tree):
    """The inverse of `_to_minor`: the env axis back in front."""
    return jax.tree.map(lambda a: jnp.moveaxis(a, -1, 0), tree)


KERNELS = ("xla", "native", "auto")


def resolve_kernel(kernel: str) -> str:
    """The kernel a `step_batch` choice runs: "xla" or "native" ("auto": native where available).

    Raises ValueError for an unknown name and `jaxiil.rod.native.NativeUnavailable` (saying
    why) for "native" where the fused kernel cannot run."""
    if kernel not in KERNELS:
        raise ValueError(f"kernel must be one of {', '.join(KERNELS)}, got {kernel!r}")
    if kernel == "xla":
        return kernel
    from jaxiil.arm import native

    reason = native.unavailable_reason()
    if reason is None:
        return "native"
    if kernel == "auto":
        return "xla"
    raise native.NativeUnavailable(f"the env's fused kernel: {reason}")


def reset_key(step_key: jax.Array) -> jax.Array:
    """The key an auto-reset in `step(step_key, ...)` resets with."""
    return jax.random.split(step_key)[0]


def _range(value) -> jax.Array:
    return jnp.asarray(_as_range(value), jnp.float32)


def _settle(params: RodParams, state: RodState, dt: float, n_substeps: int) -> RodState:
    """The arm hanging under gravity, run to rest once with heavy damping (cached by callers)."""
    base = rod.base_at_rest(state)
    heavy = params.replace(damping=jnp.asarray(SETTLE_DAMPING, params.damping.dtype))
    scene = rod.Scene(
        params=heavy, dt=jnp.asarray(dt), base=base, planes=_ground(), contact=rod.default_contact()
    )
    settled, _ = jax.jit(rod.advance, static_argnums=2)(scene, state, n_substeps)
    zeros_v, zeros_w = jnp.zeros_like(settled.v), jnp.zeros_like(settled.omega)
    return settled.replace(v=zeros_v, omega=zeros_w, t=jnp.zeros_like(settled.t))


_PARAMS_CACHE: dict = {}


def _default_params(cfg: ArmEnvConfig) -> EnvParams:
    """EnvParams of a config (the rest state is simulated once per config and cached)."""
    # keyed on the precision too: params built under jax.enable_x64 are float64 leaves
    key = (cfg, bool(jax.config.jax_enable_x64))
    if key in _PARAMS_CACHE:
        return _PARAMS_CACHE[key]
    arm, td, bc, task = cfg.arm, cfg.tendons, cfg.base, cfg.task
    start = (bc.start[0], bc.start[1], arm.base_height)
    e_lo, e_hi = _as_range(arm.youngs_modulus)
    e_mid = 0.5 * (e_lo + e_hi)
    ratio = arm.shear_ratio()
    d_lo, d_hi = _as_range(arm.damping)
    rod_nominal, straight = rod.straight_rod(
        arm.n_elem,
        arm.length,
        arm.radius,
        arm.density,
        e_mid,
        ratio * e_mid,
        base=start,
        damping=0.5 * (d_lo + d_hi),
    )
    rod_unit, _ = rod.straight_rod(
        arm.n_elem, arm.length, arm.radius, arm.density, 1.0, ratio, base=start
    )
    rest = _settle(rod_nominal, straight, task.dt, int(round(task.settle_time / task.dt)))
    offsets, anchors = tendons.routing_of(td, arm.n_elem, arm.length)  # every routing key
    offsets, anchors = jnp.asarray(offsets, jnp.float32), jnp.asarray(anchors, jnp.float32)
    directors = straight.Q[:, :, 0]
    rest_len = (
        tendons.path_lengths(rest, offsets, anchors, jnp.asarray(start, jnp.float32), directors)
        + td.slack
    )
    gains = base_mod.design_gains(bc.settling_time, bc.overshoot, bc.integral_pole_ratio)
    o = cfg.object
    f32 = lambda v: jnp.asarray(v, jnp.float32)  # noqa: E731
    params = EnvParams(
        ranges=Ranges(
            youngs_modulus=_range(arm.youngs_modulus),
            damping=_range(arm.damping),
            tendon_stiffness=_range(td.stiffness),
            object_radius=_range(o.radius),
            object_height=_range(o.height),
            object_mass=_range(o.mass),
            object_friction=_range(o.friction),
            ground_friction=_range(o.ground_friction),
        ),
        rod_unit=rod_unit,
        rest_rod=rest,
        tendon_offsets=offsets,
        tendon_anchors=anchors,
        tendon_rest_length=rest_len,
        tendon_friction=f32([td.friction, td.friction]),
        tendon_friction_length=f32(td.friction_length),
        max_pull=f32(td.max_pull),
        spool_speed=f32(td.speed),
        tendon_stall_tension=f32(td.stall_tension if td.stall_tension > 0 else np.inf),
        kp=f32(gains.kp),
        ki=f32(gains.ki),
        kd=f32(gains.kd),
        workspace_lo=f32([bc.workspace_x[0], bc.workspace_y[0]]),
        workspace_hi=f32([bc.workspace_x[1], bc.workspace_y[1]]),
        base_speed=f32(bc.speed),
        base_start=f32(start),
        base_directors=directors,
        region_lo=f32([o.region_x[0], o.region_y[0]]),
        region_hi=f32([o.region_x[1], o.region_y[1]]),
        clearance=f32(o.clearance),
        lift_height=f32(task.lift_height),
        contact_threshold=f32(task.contact_threshold),
        encounter_force=f32(task.encounter_force),
        contact=rod.default_contact(),
        gravity=f32([0.0, 0.0, -9.81]),
        weights=rewards.weights_from_config(cfg.rewards),
    )
    # strong dtypes throughout, so params built elsewhere with jnp.asarray(...) match
    params = jax.tree.map(lambda x: jnp.asarray(x, dtype=x.dtype), params)
    _PARAMS_CACHE[key] = params
    return params


def checked_action(action) -> np.ndarray:
    """An action checked outside jit: (4,) finite numbers, else ValueError (inside jit a
    non-finite entry is replaced by 0 and counted in info["nan_action"] instead)."""
    a = np.asarray(action, dtype=np.float64)
    if a.shape[-1:] != (4,):
        raise ValueError(
            f"an action is 4 numbers (tendon 1, tendon 2, base x, base y), got shape {a.shape}"
        )
    if not np.all(np.isfinite(a)):
        raise ValueError(f"non-finite action {a.tolist()}")
    return a


def make_env(config: ArmEnvConfig | None = None) -> BlindGraspEnv:
    """The env of a config (the default config when None)."""
    return BlindGraspEnv(config or ArmEnvConfig())
