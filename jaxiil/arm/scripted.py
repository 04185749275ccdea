"""A privileged scripted grasp: an oracle that probes whether the blind-grasp task is solvable.

It reads the object's true position from the env state, which no learner ever observes, so it
is a solvability probe of a task design (does some plain strategy lift the object?), never a
learner's input or a baseline to compare a blind policy with.

The strategy is written for the `finger` tendon routing (jaxiil.arm.tendons): tendon 1 bends an
elbow, which at a right angle holds the lower arm out horizontally (the finger, pointing along
the elbow's direction e in the world), and tendon 2 curls the finger round towards the side f
(e turned a quarter turn, towards the tendon's offset). An episode, in control steps k:

    k < approach_steps     tendons released, the base moves to the grasp point: the object at
                           reach * e + side * f from the base (beside the finger's root); near
                           the object the base slides round it (the hanging arm never walks
                           through it) and it slows down on arrival, so the arm stops swinging
    next elbow_steps       tendon 1 at `elbow`: the finger rises to horizontal, passing beside
                           the object, and settles
    next curl_steps        tendon 2 ramps from released to `curl`, closing the finger round the
                           object; tendon 1 ramps to `elbow_final` meanwhile (tendon 2's
                           tension shortens the arm's backbone, which would slacken tendon 1
                           and drop the elbow)
    then                   both held, through the env's lift test (its base commands ignored)

How tight the finger must close depends on the object's width: after a 12-step approach, at
0.15 kg on arm_stable_20s.yaml's arm, the default curl 0.65 lifted none of 32 objects of 2 cm
and 72-84 % of those of 2.25-3 cm; curl 0.7 lifted 72-91 % of every width from 2 to 3 cm, and
0.75 or more lifted less and knocked the widest over (session 17,
experiments/scripts/grasp_plan_sweep.py).
That gain is the clean approach's only: as a teacher after a search, 0.7 lifted no more
(after teacher_probe.py's raster search on that file, 256 episodes: 40.2 % at 0.65, 40.6 % at
0.7, 27.3 % at 0.75; after cpu_oracle_iil.yaml's learned search, search_probe.py: 33.6 % and
26.6 %), since the objects a search touches early are lifted 77 % of the time either way. The
default stays at 0.65; a guide sets its own (`guide.curl`).

Everything is a pure function of (step index, state): jit- and vmap-able.

Where it works (experiments/configs/arm_graspable.yaml, n_elem 10, dt 2e-4): the finger rises
to z ~ 0.25 m, so the object must be taller than that (below 0.25 m nothing was lifted), and
its pinch holds light objects (20-150 g: ~97 % lifted; 200-300 g: ~20 %). The plan's defaults
were found by random search on that design (E = 2 MPa); on a softer arm the same commands bend
the elbow past a right angle.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from jaxiil.errors import InputError


@struct.dataclass
class FingerGrasp:
    """The oracle's plan (lengths in metres, commands in [-1, 1], times in control steps).

    reach, side: the object's centre from the base along e and f at the grasp.
    elbow, elbow_final: tendon 1's command while the finger rises and after the curl; it
      follows the curl's ramp `elbow_lag` (a fraction of it) late, once tendon 2 has taken up
      its slack and begins to shorten the backbone.
    curl_from, curl: tendon 2's command at the start and the end of its ramp.
    approach_steps, elbow_steps, curl_steps: the phases' lengths.
    keep_out: the base stays this far from the object's centre on its way (m).
    slow_radius: within this distance of the grasp point the base slows down linearly.
    elbow_dir, curl_dir: e and f in the world's x, y, (2,) each (from the routing's phase).
    """

    reach: float = 0.02
    side: float = 0.048
    elbow: float = -0.05
    elbow_final: float = 0.13
    curl_from: float = -0.8
    curl: float = 0.65
    elbow_lag: float = 0.5
    keep_out: float = 0.075
    slow_radius: float = 0.04
    elbow_dir: tuple = (1.0, 0.0)
    curl_dir: tuple = (0.0, -1.0)
    approach_steps: int = struct.field(pytree_node=False, default=18)
    elbow_steps: int = struct.field(pytree_node=False, default=6)
    curl_steps: int = struct.field(pytree_node=False, default=6)


def finger_directions(env) -> tuple[tuple[float, float], tuple[float, float]]:
    """World (x, y) of the elbow's direction e and the curl's side f for an env's routing.

    The hanging arm's material frame (d1, d2) at the base turned by the routing's phase: the
    elbow bends towards cos(phi) d1 + sin(phi) d2, the curl towards the quarter turn after.
    """
    td = env.config.tendons
    if td.routing != "finger":
        raise InputError(
            f"the scripted finger grasp needs tendons.routing finger, got {td.routing}"
        )
    q = np.asarray(env.default_params.base_directors)  # rows d1, d2, d3 (world)
    phi = np.deg2rad(td.phase_deg)
    e = np.cos(phi) * q[0] + np.sin(phi) * q[1]
    f = -np.sin(phi) * q[0] + np.cos(phi) * q[1]
    return (float(e[0]), float(e[1])), (float(f[0]), float(f[1]))


def finger_grasp(env, **plan) -> FingerGrasp:
    """The plan for an env (directions from its routing), any field overridden by `plan`."""
    e, f = finger_directions(env)
    return FingerGrasp(elbow_dir=e, curl_dir=f, **plan)


def grasp_point(plan: FingerGrasp, object_xy: jax.Array) -> jax.Array:
    """Where the base stands at the grasp: the object minus (reach e + side f), (..., 2)."""
    e, f = jnp.asarray(plan.elbow_dir), jnp.asarray(plan.curl_dir)
    return object_xy - plan.reach * e - plan.side * f


def base_command(
    plan: FingerGrasp, target: jax.Array, goal: jax.Array, obstacle: jax.Array, step_size
) -> jax.Array:
    """The base's velocity command towards `goal` that keeps out of the object's disc, (2,).

    Args:
      target: the base's current target x, y (what earlier commands moved), (2,).
      goal, obstacle: the grasp point and the object's centre, (2,) each.
      step_size: metres the target moves in a control step at command 1.
    """
    to_goal = goal - target
    dist_goal = jnp.sqrt(jnp.sum(to_goal**2) + 1e-12)
    direction = to_goal / dist_goal
    away = target - obstacle
    dist_obj = jnp.sqrt(jnp.sum(away**2) + 1e-12)
    normal = away / dist_obj
    # inside the keep-out disc (and not yet at the grasp point, which is inside it): drop the
    # part of the motion heading into the object and slide round it on the goal's side
    inward = jnp.minimum(jnp.dot(direction, normal), 0.0)
    tangent = direction - inward * normal
    push_out = jnp.clip((plan.keep_out - dist_obj) / plan.keep_out, 0.0, 1.0)
    slide = tangent + push_out * normal
    slide = slide / jnp.sqrt(jnp.sum(slide**2) + 1e-12)
    guard = (dist_obj < plan.keep_out) & (dist_goal > plan.slow_radius)
    heading = jnp.where(guard, slide, direction)
    # full speed far away, slower within slow_radius (the arm hanging below stops swinging),
    # and never past the goal in one step
    speed = jnp.minimum(dist_goal / step_size, jnp.clip(dist_goal / plan.slow_radius, 0.1, 1.0))
    return jnp.clip(speed * heading, -1.0, 1.0)


def act(plan: FingerGrasp, step_size, step_index: jax.Array, state) -> jax.Array:
    """The oracle's action at control step `step_index` of an episode, (4,) in [-1, 1].

    Args:
      plan: a FingerGrasp (see `finger_grasp`).
      step_size: metres the base target moves in a control step at command 1
        (env.config.base.speed * env.config.task.control_dt).
      step_index: () int, control steps done in the episode (state.step).
      state: one env's EnvState (privileged: its object position is read).
    """
    k = jnp.asarray(step_index)
    obj_xy = state.obj.position[:2]
    goal = grasp_point(plan, obj_xy)
    v = base_command(plan, state.base.target[:2], goal, obj_xy, step_size)
    k_elbow = plan.approach_steps
    k_curl = k_elbow + plan.elbow_steps
    ramp = jnp.clip((k - k_curl + 1) / plan.curl_steps, 0.0, 1.0)
    lagged = jnp.clip((ramp - plan.elbow_lag) / jnp.maximum(1.0 - plan.elbow_lag, 1e-3), 0.0, 1.0)
    t1 = jnp.where(k < k_elbow, -1.0, plan.elbow + (plan.elbow_final - plan.elbow) * lagged)
    t2 = jnp.where(k < k_curl, -1.0, plan.curl_from + (plan.curl - plan.curl_from) * ramp)
    v = jnp.where(k < k_elbow, v, 0.0)
    return jnp.stack([t1, t2, v[0], v[1]]).astype(jnp.float32)


def policy(env, **plan):
    """The oracle as a policy `(key, step_index, state) -> action` for one env (vmap it for a
    batch); the key is unused (the oracle is deterministic)."""
    p = finger_grasp(env, **plan)
    phases = p.approach_steps + p.elbow_steps + p.curl_steps
    if phases > env.config.task.task_steps:
        raise InputError(
            f"the scripted finger grasp takes {phases} control steps before the lift, "
            f"more than the task's {env.config.task.task_steps} (task.task_time)"
        )
    step_size = env.config.base.speed * env.config.task.control_dt

    def run(key, step_index, state):
        del key
        return act(p, step_size, step_index, state)

    return run


def after_contact(plan: FingerGrasp, step_size, control_dt, task_steps: int, state):
    """The oracle's grasp timed from an episode's first contact, for one env (a teacher).

    Before the contact it has nothing to say (`active` false: whoever searches keeps acting).
    From it on, the plan runs with its approach starting at the contact, so the elbow rises
    `plan.approach_steps` control steps later, or earlier where the lift test would otherwise
    begin before the curl is done (a late contact: a shorter approach, or none).

    Args:
      plan, step_size: as in `act` (plan.approach_steps: steps from the contact to the elbow).
      control_dt: s per control step; task_steps: control steps before the lift.
      state: one env's EnvState (privileged: its object position and contact time are read).

    Returns:
      action (4,) in [-1, 1] and active () bool (the episode has touched the object).
    """
    # encounter_time is the end of the contact's control step: the steps done by then
    touched_at = jnp.round(state.encounter_time / control_dt).astype(jnp.int32)
    latest = task_steps - plan.elbow_steps - plan.curl_steps
    elbow_at = jnp.minimum(touched_at + plan.approach_steps, latest)
    since = state.step - (elbow_at - plan.approach_steps)
    return act(plan, step_size, since, state), state.encounter


def contact_teacher(env, approach_steps: int = 12, **plan):
    """`after_contact` for an env as `(state) -> (action, active)` for one env (vmap it); any
    other field of the plan overridden by `plan` (e.g. `curl`)."""
    p = finger_grasp(env, approach_steps=approach_steps, **plan)
    cfg = env.config
    if p.elbow_steps + p.curl_steps > cfg.task.task_steps:
        raise InputError(
            f"the scripted finger grasp needs {p.elbow_steps + p.curl_steps} control steps "
            f"before the lift, more than the task's {cfg.task.task_steps} (task.task_time)"
        )
    step_size = cfg.base.speed * cfg.task.control_dt

    def teach(state):
        return after_contact(p, step_size, cfg.task.control_dt, cfg.task.task_steps, state)

    return teach


# Where the object's centre lies from the base target at the end of the first contact's control
# step, along the direction the base was moving: the median of 105 first contacts of a raster
# sweep on the graspable design (2.5 cm, spread 1.1 cm; across it, spread 2.1 cm about 0).
CONTACT_AHEAD = 0.025


@struct.dataclass
class BlindMemory:
    """What the blind teacher remembers of an episode (one env).

    Attributes:
      estimate: (2,) its estimate of the object's x, y, fixed at the first contact.
      fixed: () bool, the estimate has been made.
    """

    estimate: jax.Array
    fixed: jax.Array

    @staticmethod
    def empty() -> BlindMemory:
        return BlindMemory(jnp.zeros(2, jnp.float32), jnp.zeros((), bool))


def blind_contact_teacher(env, approach_steps: int = 12, ahead: float = CONTACT_AHEAD, **plan):
    """The contact teacher acting on what a blind policy could know: `(state, memory,
    prev_action, reset) -> (action, active, memory)` for one env (vmap it); `plan` as in
    `contact_teacher`.

    At the first step after the contact it fixes its estimate of the object, `ahead` metres
    beyond the base target along the direction of the previous base command (the one that
    made the contact), and from then on runs `after_contact` on that estimate instead of the
    object's true position. The estimate depends only on the base's own commands and the
    moment of the contact, both of which the IIP's history carries (its actions; the IMUs feel
    the touch), so the teacher is a function of the IIP's own information: its actions can be
    imitated exactly, with none of the averaging over unseen object positions that imitating
    the privileged teacher forces. It pays for that in precision: after a raster search with a
    contact in the first 16 control steps it lifted 35 % of the objects, the privileged
    teacher 63 % (experiments/scripts/teacher_probe.py).

    It still reads privileged state for its timing (the contact's moment and the base target,
    which the policy knows only through its own commands): those are what a blind policy can
    infer, not what it observes directly.
    """
    privileged = contact_teacher(env, approach_steps, **plan)

    def teach(state, memory: BlindMemory, prev_action, reset):
        memory = jax.tree.map(lambda m, e: jnp.where(reset, e, m), memory, BlindMemory.empty())
        heading = prev_action[2:] / (jnp.sqrt(jnp.sum(prev_action[2:] ** 2)) + 1e-6)
        guess = state.base.target[:2] + ahead * heading
        fix = state.encounter & ~memory.fixed
        memory = BlindMemory(
            estimate=jnp.where(fix, guess, memory.estimate).astype(jnp.float32),
            fixed=memory.fixed | state.encounter,
        )
        seen = state.replace(
            obj=state.obj.replace(position=state.obj.position.at[:2].set(memory.estimate))
        )
        action, active = privileged(seen)
        return action, active, memory

    return teach
