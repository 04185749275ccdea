"""A blind two-touch grasp: a teacher whose every decision rests on what a blind policy can know.

The privileged contact teacher (jaxiil.arm.scripted.contact_teacher) reads the object's true
position; a blind IIP imitating it can only learn the mean of its actions over the places its
history leaves open, and that mean runs into the object (docs/results.md, session 6). The
one-touch blind teacher (scripted.blind_contact_teacher) plans on an estimate from the first
contact alone, 2.5 cm ahead of the base along its motion, and that estimate spreads 2 cm
across the motion, more than the grasp tolerates: it lifts about half of what the privileged
teacher lifts.

This teacher touches twice. The first contact, made by the hanging arm wherever the search
made it, fixes a rough estimate (as the one-touch teacher's). It then

    reposition   tendons released, the base goes round the estimate to a sweep start
                 `behind` metres before it along -f and `root` metres before it along -e
                 (e: where the raised finger points, f: the side it curls to;
                 scripted.finger_directions), keeping out of the estimate's disc
    raise        tendon 1 at `elbow`: the finger rises to horizontal, clear of the object
    sweep        the base moves along +f at `sweep_speed` until the finger touches again
    curl         tendon 2 ramps to `curl` over `curl_steps`, tendon 1 to `elbow_final`; held
                 through the env's lift test

The sweep is what makes it tolerant: the second touch finds the object along f wherever it is
(the estimate's worst direction), and the object then lies beside the finger's root, where the
curl wraps it (a finger swept into an object curls round it when the contact is within about
6 cm of the root, and only pushes it when it is farther out). So the estimate need only be
right along e to a few centimetres.

What it reads: the env's contact flags (`state.encounter`, `state.contact_prev`), meant to
stand for the touch the IMUs feel (a blind policy must learn to detect it; after a gentle
search the first one is a 0.04 N graze that a trained reader of the observations detects no
better than a clock: docs/results.md, session 14), the base target (the sum
of the policy's own base commands), the previous action (its own) and, for the estimate from
the arm (`from_arm`), the IMUs' orientations (the policy's observation). Never the object.
Everything is a pure function of (state, memory, previous action): jit- and vmap-able.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from jaxiil.arm import imu, scripted
from jaxiil.errors import InputError

# the guide's two-touch teachers (guide.policy): the first estimate from the base's command, or
# from the touching part of the arm with a wider berth round it (session 9: after a learned
# search the arm's estimate is off by 4.3 cm, the command's by 7.1 cm: medians over 128
# episodes, experiments/scripts/search_probe.py)
VARIANTS = {
    "finger_touch": {},
    "finger_touch_arm": {"from_arm": True, "keep_out": 0.1},
}

# modes of the teacher's episode (TouchMemory.mode)
SEARCH, REPOSITION, RAISE, SWEEP, CURL = 0, 1, 2, 3, 4


@struct.dataclass
class TouchGrasp:
    """The two-touch plan (lengths in metres, commands in [-1, 1], times in control steps).

    ahead: the first touch's estimate lies this far beyond the base target along the command
      that made it (scripted.CONTACT_AHEAD, measured on a raster search).
    arm_ahead: or, estimated from the arm (`touch_teacher(from_arm=True)`), this far beyond
      the touching part of the arm along its motion: the arm's radius plus a mean object's.
    root, behind: the sweep starts with the estimate `root` along e and `behind` along f from
      the base.
    elbow, elbow_final, curl, curl_from: tendon commands (as scripted.FingerGrasp's).
    sweep_speed: base command along f while sweeping.
    reposition_speed: the largest base command while going round (a hanging arm swung fast
      round the object hits it).
    arrive: the reposition ends within this distance of the sweep start.
    keep_out: the reposition keeps the base this far from the estimate (scripted.base_command).
    slow_radius: within this distance of the sweep start the base slows down linearly.
    reposition_steps, raise_steps, sweep_steps, curl_steps: most steps of each phase (the raise
      and the curl always take theirs; the reposition ends on arrival, the sweep at the touch).
    elbow_dir, curl_dir: e and f in the world's x, y.
    """

    ahead: float = scripted.CONTACT_AHEAD
    arm_ahead: float = 0.037
    root: float = 0.05
    behind: float = 0.09
    elbow: float = -0.05
    elbow_final: float = 0.13
    curl_from: float = -0.8
    curl: float = 0.65
    sweep_speed: float = 0.5
    reposition_speed: float = 1.0
    arrive: float = 0.005
    keep_out: float = 0.075
    slow_radius: float = 0.04
    elbow_dir: tuple = (1.0, 0.0)
    curl_dir: tuple = (0.0, -1.0)
    reposition_steps: int = struct.field(pytree_node=False, default=15)
    raise_steps: int = struct.field(pytree_node=False, default=4)
    sweep_steps: int = struct.field(pytree_node=False, default=16)
    curl_steps: int = struct.field(pytree_node=False, default=6)


@struct.dataclass
class TouchMemory:
    """What the two-touch teacher remembers of an episode (one env).

    Attributes:
      estimate: (2,) the object's x, y as the first touch placed it.
      mode: () int32, SEARCH (no touch yet), REPOSITION, RAISE, SWEEP or CURL.
      since: () int32, control steps spent in the mode.
      arm: (5, 2) the base and the IMUs in x, y in the world at the previous step (the arm's
        shape from its IMUs, `arm_offsets`, plus the base target), for the touching part's
        motion; kept at zero by the teacher that estimates from the base's command alone.
    """

    estimate: jax.Array
    mode: jax.Array
    since: jax.Array
    arm: jax.Array

    @staticmethod
    def empty() -> TouchMemory:
        zero = jnp.zeros((), jnp.int32)
        return TouchMemory(jnp.zeros(2, jnp.float32), zero, zero, jnp.zeros((5, 2), jnp.float32))


def touch_grasp(env, **plan) -> TouchGrasp:
    """The plan for an env (its finger's directions), any field overridden by `plan`."""
    e, f = scripted.finger_directions(env)
    p = TouchGrasp(elbow_dir=e, curl_dir=f, **plan)
    if p.raise_steps + p.curl_steps + 2 > env.config.task.task_steps:
        raise InputError(
            f"the two-touch grasp needs at least {p.raise_steps + p.curl_steps + 2} control "
            f"steps before the lift, more than the task's {env.config.task.task_steps} "
            "(task.task_time)"
        )
    return p


def arm_offsets(observation: jax.Array, fractions, length: float) -> jax.Array:
    """Where the IMUs are from the base, in x, y, from the observation alone, (5, 2).

    Row 0 is the base itself (0, 0); row k the k-th IMU. Each stretch of the arm between two
    IMUs (the first from the base) is taken as straight along the mean of the tangents at its
    ends, with the base's tangent straight down (the arm hangs from a base that does not turn).
    This is the shape a blind policy's own IMUs tell it.

    Args:
      observation: (36,) the four IMU rotation matrices, row-major (jaxiil.arm.imu).
      fractions: the IMUs' arc-length fractions, base to tip (4,).
      length: the arm's rest length, m.
    """
    rot = observation.reshape(4, 3, 3)
    tangent = rot[:, :, 2]  # d3 of each IMU in the world (R's third column)
    ends = jnp.concatenate([jnp.array([[0.0, 0.0, -1.0]]), tangent], axis=0)  # (5, 3)
    s = jnp.concatenate([jnp.zeros(1), jnp.asarray(fractions, jnp.float32) * length])
    pieces = 0.5 * (ends[1:] + ends[:-1]) * (s[1:] - s[:-1])[:, None]
    return jnp.concatenate([jnp.zeros((1, 2)), jnp.cumsum(pieces[:, :2], axis=0)], axis=0)


def point_on_arm(offsets: jax.Array, fractions, fraction) -> jax.Array:
    """The arm's x, y at an arc-length fraction, (2,): linear between the five rows of
    `arm_offsets` (the base and the IMUs; offsets, or places in the world with the base target
    added), beyond the last IMU its value."""
    s = jnp.concatenate([jnp.zeros(1), jnp.asarray(fractions, jnp.float32)])
    return jnp.stack([jnp.interp(fraction, s, offsets[:, i]) for i in range(2)])


def first_touch_estimate(plan: TouchGrasp, target, heading, touch_motion=None) -> jax.Array:
    """The object's x, y as a first touch places it, (2,).

    Without `touch_motion`: `ahead` beyond the base target along the heading (the touching
    command's direction). With it, (place, step) of the touching part of the arm in the world
    (x, y each, from `point_on_arm` now and a step ago): `arm_ahead` beyond that place along
    its own motion. A swinging arm touches with whatever part runs into the object, and that
    part's motion, not the base's command, says where the object stood.
    """
    if touch_motion is None:
        return target + plan.ahead * heading
    place, step = touch_motion
    direction = step / (jnp.sqrt(jnp.sum(step**2)) + 1e-6)
    return place + plan.arm_ahead * direction


def next_mode(plan: TouchGrasp, memory: TouchMemory, touched, touching, arrived, steps_left):
    """The mode after this step's observations (at most one change a step), () int32.

    Args:
      touched: () bool, the episode has touched the object (the first touch is made).
      touching: () bool, the arm touches it now.
      arrived: () bool, the base target is at the sweep start.
      steps_left: () int, control steps before the lift test.
    """
    m, n = memory.mode, memory.since
    mode = jnp.select(
        [
            (m == SEARCH) & touched,
            (m == REPOSITION) & (arrived | (n >= plan.reposition_steps)),
            (m == RAISE) & (n >= plan.raise_steps),
            # the touch that ends the sweep comes after its first step (the raise's own
            # contact, if any, is the first touch still being felt)
            (m == SWEEP) & ((touching & (n >= 1)) | (n >= plan.sweep_steps)),
        ],
        [REPOSITION, RAISE, SWEEP, CURL],
        m,
    )
    # whatever the phase, the curl must be done before the lift
    late = (mode > SEARCH) & (mode < CURL) & (steps_left <= plan.curl_steps + 1)
    return jnp.where(late, CURL, mode).astype(jnp.int32)


def act(plan: TouchGrasp, step_size, mode, since, estimate, target) -> jax.Array:
    """The teacher's action in a mode, (4,) in [-1, 1] (tendon 1, tendon 2, base x, y).

    Args:
      step_size: metres the base target moves in a control step at command 1.
      mode, since: the mode this step runs and the steps already spent in it.
      estimate: (2,) the object's place as the first touch fixed it.
      target: (2,) the base target (what the policy's base commands have moved).
    """
    e, f = jnp.asarray(plan.elbow_dir), jnp.asarray(plan.curl_dir)
    start = estimate - plan.root * e - plan.behind * f
    around = scripted.FingerGrasp(keep_out=plan.keep_out, slow_radius=plan.slow_radius)
    go_round = scripted.base_command(around, target, start, estimate, step_size)
    v = jnp.select(
        [mode == REPOSITION, mode == SWEEP],
        [plan.reposition_speed * go_round, plan.sweep_speed * f],
        jnp.zeros(2),
    )
    ramp = jnp.clip((since + 1) / plan.curl_steps, 0.0, 1.0)
    # tendon 1 follows the curl's second half: tendon 2's tension shortens the backbone and
    # would otherwise let the elbow drop (scripted.FingerGrasp's elbow_lag)
    late_half = jnp.clip(2.0 * ramp - 1.0, 0.0, 1.0)
    t1 = jnp.select(
        [mode <= REPOSITION, mode == CURL],
        [-1.0, plan.elbow + (plan.elbow_final - plan.elbow) * late_half],
        plan.elbow,
    )
    t2 = jnp.where(mode == CURL, plan.curl_from + (plan.curl - plan.curl_from) * ramp, -1.0)
    return jnp.concatenate([jnp.stack([t1, t2]), v]).astype(jnp.float32)


def touch_teacher(env, from_arm: bool = False, **plan):
    """The two-touch grasp as a guide's teacher: `(state, memory, prev_action, reset) ->
    (action, active, memory)` for one env (vmap it); `active` from the first touch on.

    `state` is the env's state before the step, `prev_action` the action of the step before
    (the one whose motion made a fresh touch), `reset` whether this step starts an episode.
    With `from_arm`, the first touch's estimate also uses the arm's shape that the IMUs give
    (`first_touch_estimate`).
    """
    p = touch_grasp(env, **plan)
    cfg = env.config
    step_size = cfg.base.speed * cfg.task.control_dt
    task_steps = cfg.task.task_steps
    e, f = jnp.asarray(p.elbow_dir), jnp.asarray(p.curl_dir)
    fractions = cfg.sensors.imu_fractions

    def teach(state, memory: TouchMemory, prev_action, reset):
        memory = jax.tree.map(lambda m, z: jnp.where(reset, z, m), memory, TouchMemory.empty())
        target = state.base.target[:2]
        heading = prev_action[2:] / (jnp.sqrt(jnp.sum(prev_action[2:] ** 2)) + 1e-6)
        first = (memory.mode == SEARCH) & state.encounter
        motion, arm = None, memory.arm  # the arm's shape only where the estimate uses it
        if from_arm:
            seen = imu.observation(state.rod, env.imu_elements)
            arm = target + arm_offsets(seen, fractions, cfg.arm.length)  # (5, 2) in the world
            # the touching element (the first in contact), at its arc fraction on the shape
            touching_at = (jnp.argmax(state.contact_prev) + 0.5) / env.n_elem
            now = point_on_arm(arm, fractions, touching_at)
            before = point_on_arm(memory.arm, fractions, touching_at)
            motion = (now, now - before)
        guess = first_touch_estimate(p, target, heading, motion)
        estimate = jnp.where(first, guess, memory.estimate)
        start = estimate - p.root * e - p.behind * f
        arrived = jnp.sqrt(jnp.sum((start - target) ** 2)) < p.arrive
        mode = next_mode(
            p,
            memory,
            state.encounter,
            jnp.any(state.contact_prev),
            arrived,
            task_steps - state.step,
        )
        since = jnp.where(mode == memory.mode, memory.since, 0)
        action = act(p, step_size, mode, since, estimate, target)
        since = (since + 1).astype(jnp.int32)
        memory = TouchMemory(estimate.astype(jnp.float32), mode, since, arm.astype(jnp.float32))
        return action, mode > SEARCH, memory

    return teach
