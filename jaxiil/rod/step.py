"""One substep of the rod, and many substeps in a `lax.scan`.

`substep` is the one place where the force terms are summed:

    internal (stretch/shear, bend/twist, rigid-body couples) + gravity + user loads + contact

Which terms exist is decided in Python at trace time from the `Scene` (an absent obstacle
kind, load or clamp costs nothing), as MJX does with its disable flags.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
from flax import struct

from jaxiil.rod import boundary, contact, elastic, integrator, loads
from jaxiil.rod import math as rm
from jaxiil.rod.geometry import geometry
from jaxiil.rod.types import (
    BasePose,
    ContactParams,
    Cylinders,
    Loads,
    Planes,
    RodParams,
    RodState,
)

# a state is called blown up when it is non-finite or beyond these (no soft arm gets there)
RUNAWAY_SPEED = 100.0  # m/s, node speed
RUNAWAY_SPIN = 1.0e5  # rad/s, element angular speed
RUNAWAY_STRETCH = 5.0  # any node farther from node 0 than this many rod lengths
# split the substep into separately compiled stages (see `_stage`); read at trace time
STAGED = True


@struct.dataclass
class Scene:
    """Everything a substep needs besides the state.

    Attributes:
      params: the rod.
      dt: substep, seconds, () or (*B).
      base: the clamp's pose at the start of the substep, or None for a free rod.
      loads: external loads, held over the substep.
      cylinders, planes: obstacles, or None.
      contact: penalty contact constants.
      rigid_clamp: hold element 0's frame rigidly at the base pose, as PyElastica's fixed
        constraint does, instead of through the half element between clamp and centre
        (see `boundary.clamp_couple`; static).
    """

    params: RodParams
    dt: jax.Array
    base: BasePose | None = None
    loads: Loads = struct.field(default_factory=Loads)
    cylinders: Cylinders | None = None
    planes: Planes | None = None
    contact: ContactParams | None = None
    rigid_clamp: bool = struct.field(pytree_node=False, default=False)


class StepInfo(NamedTuple):
    """Per-substep outputs besides the state.

    Fields:
      contact_forces: contact force on each element (all obstacles), (3, n, *B), N.
      cylinder_reaction: force and torque on each cylinder, ((3, k, *B), (3, k, *B)) or None.
    """

    contact_forces: jax.Array
    cylinder_reaction: tuple[jax.Array, jax.Array] | None


def _stage(fn, *args):
    """fn(*args), computed as a separate stage of the substep.

    XLA:CPU fuses a long elementwise chain such as the substep into fusions that recompute
    shared intermediates in each of their consumers, and drops `optimization_barrier`; a
    conditional's branch is a separate computation, so its inputs and outputs are
    materialised once. The predicate is true whenever the state is finite, and XLA cannot
    fold it. Measured on the reference arm (2-core host): without obstacles, 1.5 vs 2.1 us
    per env-substep staged vs not (B = 256, one XLA device); with a cylinder, staging the
    contact as well matters at scale: 1.0e6 vs 3.9e5 env-substeps/s with the contact left
    unstaged (B = 1024 over two XLA devices, benchmarks/rod_throughput.py), although at
    B = 256 on one device the unstaged contact was ~25 % faster. Under `vmap` the cond
    becomes a select: the same values, without the staging.
    """
    if not STAGED:
        return fn(*args)
    out = jax.eval_shape(fn, *args)
    state = next(a for a in args if isinstance(a, RodState))
    go = jnp.all(jnp.isfinite(state.t))
    return jax.lax.cond(
        go, fn, lambda *_: jax.tree.map(lambda o: jnp.zeros(o.shape, o.dtype), out), *args
    )


def _internal_stretch(p: RodParams, state: RodState):
    geom = geometry(p, state.x)
    return elastic.stretch_shear(p, state, geom) + (geom,)


def _internal_bend(p: RodParams, state: RodState):
    geom = geometry(p, state.x)
    return elastic.bend_twist(p, state, geom) + elastic.rigid_body_couples(p, state, geom)


def forces_and_torques(scene: Scene, state: RodState, base: BasePose | None = None):
    """Total node forces (3, n+1, *B), material torques (3, n, *B), the geometry and info.

    `base` is the clamp's pose at this instant (the midpoint of the substep)."""
    p = scene.params
    with jax.named_scope("internal"):
        f_shear, t_shear, geom = _stage(_internal_stretch, p, state)
        t_bend = _stage(_internal_bend, p, state)
    with jax.named_scope("external"):
        f_ext, t_ext = loads.external(state, scene.loads)
        f_grav = loads.gravity(p)
    forces = f_shear + f_grav + f_ext
    torques = t_shear + t_bend + t_ext
    if scene.base is not None and not scene.rigid_clamp:
        torques = torques + _stage(boundary.clamp_couple, p, state, base)
    contact_forces = jnp.zeros_like(state.omega)
    cylinder_reaction = None
    with jax.named_scope("contact"):
        if scene.planes is not None:
            res = _stage(contact.plane_contact, p, state, scene.planes, scene.contact, scene.dt)
            forces = forces + res.node_forces
            contact_forces = contact_forces + res.element_forces
        if scene.cylinders is not None:
            res = _stage(
                contact.cylinder_contact, p, state, scene.cylinders, scene.contact, scene.dt
            )
            forces = forces + res.node_forces
            contact_forces = contact_forces + res.element_forces
            cylinder_reaction = (res.reaction_force, res.reaction_torque)
    return forces, torques, geom, StepInfo(contact_forces, cylinder_reaction)


def _is_bad(params: RodParams, state: RodState) -> jax.Array:
    """Per-rod blow-up test: non-finite or runaway state, (*B) bool."""
    finite = (
        jnp.all(jnp.isfinite(state.x), axis=(0, 1))
        & jnp.all(jnp.isfinite(state.v), axis=(0, 1))
        & jnp.all(jnp.isfinite(state.Q), axis=(0, 1, 2))
        & jnp.all(jnp.isfinite(state.omega), axis=(0, 1))
    )
    reach = jnp.max(rm.dot(state.x - state.x[:, :1], state.x - state.x[:, :1]), axis=0)
    speed = jnp.max(rm.dot(state.v, state.v), axis=0)
    spin = jnp.max(rm.dot(state.omega, state.omega), axis=0)
    limit = RUNAWAY_STRETCH * params.length
    runaway = (reach > limit * limit) | (speed > RUNAWAY_SPEED**2) | (spin > RUNAWAY_SPIN**2)
    return ~finite | runaway


def _select(flag: jax.Array, on_true: RodState, on_false: RodState) -> RodState:
    """Tree-wide select with a (*B) flag (broadcast over the leading component axes)."""
    return jax.tree.map(lambda a, b: jnp.where(flag, a, b), on_true, on_false)


def _holds(scene: Scene):
    """The functions that impose the clamp's pose and rates (chosen at trace time)."""
    if scene.rigid_clamp:
        return boundary.clamp_pose, boundary.clamp_rates
    return boundary.clamp_node, boundary.clamp_node_rate


def _drift(scene: Scene, state: RodState, tau, base_after: BasePose | None) -> RodState:
    """Positions and directors advanced by tau at constant velocities, then the clamp."""
    with jax.named_scope("drift"):
        new = _stage(integrator.kinematic_half, state, tau)
        if base_after is not None:
            new = _holds(scene)[0](new, base_after)
    return new


def _kick(scene: Scene, state: RodState, base_mid: BasePose | None) -> tuple[RodState, StepInfo]:
    """Velocities advanced by dt from the forces at the midpoint configuration `state`."""
    forces, torques, geom, info = forces_and_torques(scene, state, base_mid)
    with jax.named_scope("kick"):
        new = integrator.dynamic(scene.params, state, forces, torques, geom.dilatation, scene.dt)
        new = integrator.damp(scene.params, new, scene.dt)
        if base_mid is not None:
            new = _holds(scene)[1](new, base_mid)
    return new, info


def _freeze_if_bad(scene: Scene, old: RodState, new: RodState) -> RodState:
    """Keep `old` (flagged) wherever `new` is non-finite or runaway; other rods untouched."""
    bad = _is_bad(scene.params, new) | old.blown_up
    return _select(bad, old, new).replace(blown_up=bad, t=new.t)


def _base_after(scene: Scene, tau) -> BasePose | None:
    return None if scene.base is None else boundary.advance_base(scene.base, tau)


def substep(scene: Scene, state: RodState) -> tuple[RodState, StepInfo]:
    """Advance the rod by one substep of position Verlet (drift dt/2, kick dt, drift dt/2).

    A rod whose new state is non-finite or runaway keeps its previous state, with
    `blown_up` set; other rods in the batch are unaffected (every operation is per rod).
    """
    half = 0.5 * scene.dt
    base_mid = _base_after(scene, half)
    mid = _drift(scene, state, half, base_mid)
    mid, info = _kick(scene, mid, base_mid)
    new = _drift(scene, mid, half, _base_after(scene, scene.dt))
    return _freeze_if_bad(scene, state, new.replace(t=state.t + scene.dt)), info


def advance(scene: Scene, state: RodState, n_substeps: int) -> tuple[RodState, StepInfo]:
    """n_substeps substeps (the base moving at its velocity); the info of the last one.

    The closing half drift of one substep and the opening half drift of the next use the same
    velocities, so they are merged into one full drift (exactly: rotations about one axis
    compose by adding angles): the scan runs on midpoint states and pays for one rotation of
    the directors per substep instead of two. At the end the directors get one
    Newton-Schulz step back to orthonormality (see `math.reorthonormalize`), and the
    blow-up test runs: a rod that blew up anywhere inside is returned as it was at the
    start, flagged.

    The scan body is rematerialised (`jax.checkpoint`), so reverse-mode gradients through a
    long advance store one midpoint state per substep, not every intermediate of the forces.
    """
    dt, half = scene.dt, 0.5 * scene.dt
    base_mid = _base_after(scene, half)
    mid = _drift(scene, state, half, base_mid)

    def body(carry, _):
        mid, base_mid = carry
        mid, _ = _kick(scene, mid, base_mid)
        base_next = None if base_mid is None else boundary.advance_base(base_mid, dt)
        return (_drift(scene, mid, dt, base_next), base_next), None

    (mid, base_mid), _ = jax.lax.scan(
        jax.checkpoint(body), (mid, base_mid), None, length=n_substeps - 1
    )
    mid, info = _kick(scene, mid, base_mid)
    new = _drift(scene, mid, half, _base_after(scene, n_substeps * dt))
    new = new.replace(t=state.t + n_substeps * dt, Q=rm.reorthonormalize(new.Q))
    return _freeze_if_bad(scene, state, new), info


def advance_coupled(
    state: RodState,
    aux,
    base_mid: BasePose | None,
    n_substeps: int,
    dt,
    couple,
    react,
    rigid_clamp: bool = False,
):
    """n_substeps substeps of the rod stepping together with a subsystem it is coupled to.

    The subsystem (`aux`, any pytree: a base under feedback control, actuators, rigid bodies)
    reads the rod's midpoint configuration each substep and is advanced by the kick's result,
    so loads that depend on the state (tendons, contact with moving bodies) are evaluated
    where the rod's own forces are. The drifts are merged as in `advance` (one rotation of the
    directors per substep), and the blow-up test runs once, at the end.

    Args:
      state: the rod at the start, RodState.
      aux: the subsystem's state at the start.
      base_mid: the clamp's pose at the first substep's midpoint (None: a free rod).
      n_substeps: static.
      dt: the substep, seconds.
      couple: (mid: RodState, aux) -> (scene: Scene, aux); the substep's scene, with its
        `base` the clamp's pose at the midpoint and its loads and obstacles evaluated on `mid`
        (the rod at the midpoint, clamp applied).
      react: (aux, kicked: RodState, info: StepInfo) -> (aux, base_next_mid, base_end); the
        subsystem advanced by dt from the kick (`kicked`: the rod's new velocities, still at
        the midpoint configuration; `info`: its contact forces and reactions), the clamp's pose
        at the next substep's midpoint and at this substep's end.
      rigid_clamp: as in `Scene` (static).

    Returns:
      (rod at the end, blown-up rods kept as they were at the start and flagged; aux).
    """
    hold = boundary.clamp_pose if rigid_clamp else boundary.clamp_node

    def drift(rod, tau, pose):
        with jax.named_scope("drift"):
            new = _stage(integrator.kinematic_half, rod, tau)
            return new if pose is None else hold(new, pose)

    # the loop's carry boundary sits between `couple` and the kick: the scene's loads are
    # then materialised once as loop state, where otherwise XLA:CPU fuses the caller's load
    # computation into each of the kick's consumers and recomputes it there (the staging
    # `_stage` does for the rod's own forces is lost under vmap, which turns its cond into a
    # select). Measured on the blind-grasp env: about a third of its step time.
    def body(carry, _):
        mid, scene, aux = carry
        kicked, info = _kick(scene, mid, scene.base)
        aux, pose_next, _ = react(aux, kicked, info)
        mid = drift(kicked, dt, pose_next)
        scene, aux = couple(mid, aux)
        return (mid, scene, aux), None

    mid = drift(state, 0.5 * dt, base_mid)
    scene, aux = couple(mid, aux)
    (mid, scene, aux), _ = jax.lax.scan(
        jax.checkpoint(body), (mid, scene, aux), None, length=n_substeps - 1
    )
    kicked, info = _kick(scene, mid, scene.base)
    aux, _, pose_end = react(aux, kicked, info)
    new = drift(kicked, 0.5 * dt, pose_end)
    new = new.replace(t=state.t + n_substeps * dt, Q=rm.reorthonormalize(new.Q))
    return _freeze_if_bad(scene, state, new), aux


def simulate(
    scene: Scene, state: RodState, n_saves: int, save_every: int, kernel: str = "xla"
) -> tuple[RodState, RodState, jax.Array]:
    """Run n_saves * save_every substeps, saving every save_every-th state.

    Memory for gradients is O(n_saves + save_every) states: the inner advance is
    checkpointed as a whole, so choose save_every ~ sqrt(total) for long gradient runs.
    `kernel` (static): "xla" runs `advance`, "native" the fused CPU kernel
    (`jaxiil.rod.native.advance`: the same substeps, differentiated through `advance`).

    Returns:
      (final state, saved states stacked on a new leading axis (n_saves, ...),
       contact forces on the elements at the saves (n_saves, 3, n, *B)).
    """

    if kernel == "native":
        from jaxiil.rod import native  # the kernel module imports this one

        step = native.advance
    elif kernel == "xla":
        step = jax.checkpoint(advance, static_argnums=(2,))
    else:
        raise ValueError(f"kernel must be 'xla' or 'native', got {kernel!r}")

    def body(carry, _):
        st, sc = carry
        st, info = step(sc, st, save_every)
        if sc.base is not None:
            sc = sc.replace(base=boundary.advance_base(sc.base, sc.dt * save_every))
        return (st, sc), (st, info.contact_forces)

    (final, _), (saved, forces) = jax.lax.scan(body, (state, scene), None, length=n_saves)
    return final, saved, forces
