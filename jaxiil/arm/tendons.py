"""Two tendons routed inside the arm, their servos, and the loads their tension puts on the rod.

Routing. A tendon runs at an offset r(s) = (r1, r2, 0) from the centreline, in the material
frame, as a function of arc length s. The default is two helices of opposite handedness,

    theta_1(s) = phi + 2 pi N s / L,      theta_2(s) = phi + pi - 2 pi N s / L,
    r_k(s) = rho (cos theta_k, sin theta_k, 0),

which cross where theta_1 = theta_2 (mod 2 pi), at s = L (2 j + 1) / (4 N). Pulling one curls
the arm one way round (a helix of one handedness), the other the other way. `straight` routes
the two tendons at fixed, opposite offsets (theta = phi and phi + pi): antagonistic planar
bending. `start` (a fraction of L) moves where either routing begins: above it both tendons
run on the centreline (r = 0), which carries their tension but puts no moment on the arm, so
only the part below bends.

`finger` splits the arm at two fractions start < split: tendon 1 runs at theta = phi over
[start, split) (an elbow that bends the lower arm towards phi: pulled to a right angle, the
part below is a horizontal finger), tendon 2 at theta = phi + pi / 2 over [split, L] (it curls
the finger about the axis the elbow turned vertical, so the finger closes round a vertical
object beside it like a hand's finger); each is on the centreline elsewhere.

Loads (a discrete Cosserat-statics tendon model, Rucker & Webster, IEEE T-RO 27(6) 2011). The
tendon is a polyline from its spool anchor on the base through one point per element,
p_j = c_j + Q_j^T r(s_j) (c_j the element centre), terminated at the last point. With tension T
and u_j the unit direction of the segment leaving p_j towards the tip, the tendon pulls

    F_j = T (u_j - u_{j-1})   on the interior points (the distributed load T d^2p/ds^2),
    F_{n-1} = -T u_{n-2}      at the termination (the reaction that bends the arm),

and each force acts on its element at p_j: the force at the centre plus the couple
(p_j - c_j) x F_j. Cutting the arm anywhere, the loads distal to the cut sum to the tendon
force there, so the internal moment is m = T u x r: a straight tendon bends the arm with
curvature kappa = T rho / (E I) and a helical one also twists it by
kappa_3 = -T rho^2 theta' / (G J sqrt(1 + rho^2 theta'^2)). These are the tests' predictions.

Servos. Each tendon is wound on a position-controlled spool: the command sets a target pull
delta* in [0, max_pull]; the spool moves towards it no faster than `speed`. The tendon is
elastic with stiffness k (N/m) and natural length ell_0 - delta when the spool has reeled in
delta, so T = k max(ell - ell_0 + delta, 0) with ell the current path length: zero when slack.
A servo's torque limit caps it (`tendons.stall_tension`, default off): T <= T_stall.

Friction in the channel (default off). A tendon sliding in its channel loses tension by the
capstan law, dT/dtheta = -mu sigma T along the path's turning angle theta, with sigma the
direction in which the tendon slides through the channel there: +1 towards the spool (tension
falls towards the tip, the arm bends less than frictionless), -1 towards the tip (tension rises
towards the tip, the arm stays bent): a hysteresis loop between pulling and releasing. Segment j
carries T_j = T_servo exp(-sum_{i<=j} mu sigma_i dtheta_i), dtheta_i the turning where segment
i begins and sigma_i the direction there (`ChannelState`). The tendon at that point slides by
the spool's travel plus the change of the path length between the spool and the point, less the
change of the tendon's own stretch there (`_slide`), so sigma follows the arm's own motion as
well as the spool's and friction opposes the local sliding. (This module first had one direction
per tendon, moved by the spool alone: with the spool held, the friction of an arm moving back
and forth kept its sign.) sigma is a Dahl-like state: it moves by the local sliding over
`friction_length` (the pre-sliding displacement) and saturates at +-1, so a reversal needs that
much travel and a still tendon keeps the last direction. That pre-sliding is a stiff spring, of
about 2 mu theta T / friction_length: at mu 0.15 and 130 N, more than a 2e-4 s step resolves on
the graspable arm (docs/arm.md). The elastic tension k (stretch) is taken as the servo-end value
T_servo. Every segment's tension enters the loads; their differences are the friction the
channel passes to the arm.

Friction holds tension; it cannot make it. While paying out, the capstan law alone lets the
distal tendon carry up to T_servo exp(mu theta), more than the servo may ever have applied. So
each segment's tension is also bounded by the tendon's hold H, the largest servo-end tension it
carried since the servo end last slid inwards: H = T_servo while sigma_0 = +1 and H = max(H,
T_servo) otherwise (`holding_tension`). On the reeling-in branch the bound never binds and
without friction it is exactly T_servo. mu up to 0.5 is covered by the tests.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from jaxiil.rod import math as rm
from jaxiil.rod.types import RodState


class ChannelState(struct.PyTreeNode):
    """Where and how each tendon slides in its channel (channel friction's state).

    Attributes:
      sigma: sliding direction at the start of each segment, (2, n, *B) in [-1, 1] (+1:
        towards the spool).
      slide: where the tendon's material stands at each segment's start, measured like the
        spool's travel (`_slide`), (2, n, *B) m: its change is the tendon's sliding there.
      hold: the largest tension each channel holds while paying out, (2, *B) N.
    """

    sigma: jax.Array
    slide: jax.Array
    hold: jax.Array


class Friction(struct.PyTreeNode):
    """Channel friction's inputs to `drive`: mu (2, *B), friction_length (*B) m, the state."""

    mu: jax.Array
    length: jax.Array
    channel: ChannelState


def routing_offsets(
    routing: str,
    n_elem: int,
    length: float,
    offset: float,
    turns: float,
    phase_deg: float,
    start: float = 0.0,
    split: float | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Material-frame offsets of the two tendons at the element centres and at the anchor.

    Args:
      routing: "helix", "straight" or "finger".
      n_elem: number of elements n.
      length: arm length L, metres.
      offset: distance rho of the tendon from the centreline, metres.
      turns: helix turns N over the length (helix only).
      phase_deg: angle phi of tendon 1 at the base, degrees from d1 towards d2.
      start: fraction of L where the routing begins (the tendons on the centreline above it):
        an element is routed when the arc length of its centre is at least start * L.
      split: fraction of L where the finger routing's tendon 1 ends and tendon 2 begins
        (finger only, and required there: a caller must forward tendons.split).

    Returns:
      (element offsets (2 tendons, 3, n), anchor offsets at s = 0 (2, 3)); third component 0.
    """
    if not 0.0 <= start < 1.0:
        raise ValueError(f"routing start must be in [0, 1), got {start}")
    frac = (np.arange(n_elem) + 0.5) / n_elem
    s = frac * length
    phi = np.deg2rad(phase_deg)
    if routing == "helix":
        rate = 2.0 * np.pi * turns / length
        angles = np.stack([phi + rate * s, phi + np.pi - rate * s])
        routed = np.stack([frac >= start] * 2)
    elif routing == "straight":
        angles = np.stack([np.full_like(s, phi), np.full_like(s, phi + np.pi)])
        routed = np.stack([frac >= start] * 2)
    elif routing == "finger":
        if split is None or not start < split < 1.0:
            raise ValueError(
                f"the finger routing needs start < split < 1 (tendons.start, tendons.split), "
                f"got start {start}, split {split}"
            )
        angles = np.stack([np.full_like(s, phi), np.full_like(s, phi + 0.5 * np.pi)])
        routed = np.stack([(frac >= start) & (frac < split), frac >= split])
    else:
        raise ValueError(f"unknown tendon routing {routing!r}")
    # the spool exit: the routing's angle at s = 0, or the centreline for a tendon whose
    # routing begins below the base
    anchors = np.array([phi, phi + (0.5 * np.pi if routing == "finger" else np.pi)])
    elem = offset * np.stack([np.cos(angles), np.sin(angles), np.zeros_like(angles)], axis=1)
    elem = elem * routed[:, None, :]
    anchor = offset * np.stack([np.cos(anchors), np.sin(anchors), np.zeros(2)], axis=1)
    return elem, anchor * routed[:, :1]


def routing_of(tendon_config, n_elem: int, length: float) -> tuple[np.ndarray, np.ndarray]:
    """`routing_offsets` of a `jaxiil.arm.config.TendonConfig` (every routing key forwarded)."""
    td = tendon_config
    return routing_offsets(
        td.routing,
        n_elem,
        length,
        td.offset,
        td.turns,
        td.phase_deg,
        start=td.start,
        split=td.split,
    )


def tendon_points(state: RodState, offsets: jax.Array) -> jax.Array:
    """World positions of a tendon's points, one per element.

    Args:
      state: the rod, single (x (3, n+1), Q (3, 3, n)).
      offsets: the tendon's material offsets, (3, n).
    Returns:
      p_j = c_j + Q_j^T r_j, (3, n).
    """
    centres = 0.5 * (state.x[:, 1:] + state.x[:, :-1])
    return centres + rm.matTvec(state.Q, offsets)


def anchor_point(
    base_position: jax.Array, base_directors: jax.Array, anchor_offset: jax.Array
) -> jax.Array:
    """World position of the spool's exit on the base, (3,)."""
    # Q^T r as a sum of rows (a tiny dot under vmap is slow on CPU)
    q, r = base_directors, anchor_offset
    return base_position + q[0] * r[0] + q[1] * r[1] + q[2] * r[2]


def path_length(points: jax.Array, anchor: jax.Array) -> jax.Array:
    """Length of the polyline anchor -> p_0 -> ... -> p_{n-1}, () metres."""
    chain = jnp.concatenate([anchor[:, None], points], axis=1)
    return jnp.sum(rm.norm(chain[:, 1:] - chain[:, :-1]))


def tension(
    length: jax.Array, rest_length: jax.Array, spool: jax.Array, stiffness: jax.Array
) -> jax.Array:
    """Tendon tension T = k max(ell - ell_0 + delta, 0), N (zero when slack)."""
    return stiffness * jnp.maximum(length - rest_length + spool, 0.0)


# the turning angle at a point is measured by the chord |u_j - u_{j-1}| (= 2 sin(angle / 2)),
# smoothed at zero so that its gradient exists on a straight path
_TURN_EPS2 = 1e-12


def segment_turns(u: jax.Array, axis: int = -1) -> jax.Array:
    """The turning of a polyline where each segment begins, radians (0 for the first).

    Args:
      u: unit directions of the n segments, (3, ...) with the segments along `axis` of u
        (e.g. (3, 2, n) for two tendons, or (3, 2, n, *B) with axis 2 for a batch).
    Returns:
      u's shape without the component axis.
    """
    n = u.shape[axis]
    take = lambda a, lo, hi: jax.lax.slice_in_dim(a, lo, hi, axis=axis % u.ndim)  # noqa: E731
    du = take(u, 1, n) - take(u, 0, n - 1)
    turn = jnp.sqrt(jnp.sum(du * du, axis=0) + _TURN_EPS2) - jnp.sqrt(_TURN_EPS2)
    along = axis % u.ndim - 1  # the segment axis once the component axis is summed out
    first = jnp.zeros_like(jax.lax.slice_in_dim(turn, 0, 1, axis=along))
    return jnp.concatenate([first, turn], axis=along)


def turning_angles(u: jax.Array, axis: int = -1) -> jax.Array:
    """Accumulated turning of a polyline before each segment, radians (0 for the first).

    Args: as `segment_turns`. Returns: u's shape without the component axis.
    """
    return jnp.cumsum(segment_turns(u, axis), axis=axis % u.ndim - 1)


def friction_direction(
    sigma: jax.Array, sliding: jax.Array, friction_length: jax.Array
) -> jax.Array:
    """The sliding-direction state after the tendon slid by `sliding` (m) there, in [-1, 1]."""
    return jnp.clip(sigma + sliding / friction_length, -1.0, 1.0)


def slide_positions(
    state: RodState,
    offsets: jax.Array,
    anchors: jax.Array,
    base_position: jax.Array,
    base_directors: jax.Array,
    spool: jax.Array,
    rest_length: jax.Array,
    stiffness: jax.Array,
) -> jax.Array:
    """`ChannelState.slide` of a single rod (no stall), (2, n) m: see `_slide`."""
    chains = [
        jnp.concatenate(
            [
                anchor_point(base_position, base_directors, anchors[k])[:, None],
                tendon_points(state, offsets[k]),
            ],
            axis=1,
        )
        for k in range(offsets.shape[0])
    ]
    seg_len = jnp.stack([rm.norm(c[:, 1:] - c[:, :-1]) for c in chains])  # (2, n)
    ell = jnp.sum(seg_len, axis=1)
    elastic = tension(ell, rest_length, spool, stiffness)
    return _slide(_path_before(seg_len), ell, rest_length, spool, stiffness, elastic, elastic)


def fresh_channel(
    state: RodState,
    offsets: jax.Array,
    anchors: jax.Array,
    base_position: jax.Array,
    base_directors: jax.Array,
    spool: jax.Array,
    rest_length: jax.Array,
    stiffness: jax.Array,
) -> ChannelState:
    """A channel at rest on a single rod: no sliding direction yet, no hold."""
    slide = slide_positions(
        state, offsets, anchors, base_position, base_directors, spool, rest_length, stiffness
    )
    return ChannelState(sigma=jnp.zeros_like(slide), slide=slide, hold=jnp.zeros_like(spool))


def _path_before(seg_len: jax.Array) -> jax.Array:
    """The path length before each segment, (2, n, *B) of (2, n, *B) segment lengths: 0 for the
    first, summed in the native kernel's order (each a running sum, no difference of sums)."""
    head = jnp.cumsum(jax.lax.slice_in_dim(seg_len, 0, seg_len.shape[1] - 1, axis=1), axis=1)
    return jnp.concatenate([jnp.zeros_like(seg_len[:, :1]), head], axis=1)


def _slide(before, ell, rest_length, spool, stiffness, elastic, tension_value):
    """Where the tendon's material stands at each segment's start, (2, n, *B) m.

    A taut tendon's material at the start of segment j lies a stretched length after_j =
    ell - before_j from its tip anchor: at ell_0 - after_j (1 - T / (k ell)), measured like the
    spool's travel. So the tip never slides, the servo end slides with the spool, and a change of
    tension alone (the stretch) is not mistaken for sliding. A slack tendon moves with the spool:
    spool + before_j. The two agree where the tendon just becomes taut (ell - ell_0 + spool = 0).
    Written as spool_eff + before_j - T / k * before_j / ell, spool_eff being the spool less what
    a stalled servo gave way (ell_0 - ell + T / k when taut).
    """
    taut = elastic > 0.0
    k = jnp.where(stiffness > 0.0, stiffness, 1.0)  # a zero stiffness only ever carries T = 0
    stretch = tension_value / k  # (2, *B) m
    spool_eff = jnp.where(taut, rest_length - ell + stretch, spool)
    return spool_eff[:, None] + before * (1.0 - (stretch / ell)[:, None])


def holding_tension(
    hold: jax.Array, sigma: jax.Array, tension_value: jax.Array | None = None
) -> jax.Array:
    """The tension a channel can hold while paying out, before or after this substep's tension.

    Args:
      hold: the hold H carried from the previous substep, N (any shape).
      sigma: the servo end's sliding direction after this substep (sigma_0, same shape).
      tension_value: this substep's servo-end tension, or None for the floor that
        `drive` maxes with it.
    Returns:
      max(H', T_servo) with H' = 0 where sigma = +1 (sliding inwards, the servo end carries the
      most, so the hold restarts from it) and H' = H otherwise.
    """
    floor = jnp.where(sigma >= 1.0, jnp.zeros_like(hold), hold)
    return floor if tension_value is None else jnp.maximum(floor, tension_value)


def tendon_loads(
    points: jax.Array,
    anchor: jax.Array,
    offsets_world: jax.Array,
    tension_value: jax.Array,
    capstan: jax.Array | float = 0.0,
) -> tuple[jax.Array, jax.Array]:
    """Forces and couples one tendon of servo-end tension T puts on the elements.

    Args:
      points: tendon points p_j, (3, n), world.
      anchor: spool anchor on the base, (3,), world (its reaction goes to the base).
      offsets_world: p_j - c_j, (3, n), world.
      tension_value: T, (), N.
      capstan: mu * sigma, (): the segment arriving at p_j carries T exp(-capstan theta_j).
    Returns:
      (element forces (3, n), element torques (3, n)), world frame, for `jaxiil.rod.Loads`.
    """
    chain = jnp.concatenate([anchor[:, None], points], axis=1)
    seg = chain[:, 1:] - chain[:, :-1]
    # segments never vanish (the points lie on distinct elements), so the plain norm is safe
    u = seg / rm.norm(seg)  # u[:, j]: direction of the segment arriving at p_j
    t_seg = tension_value * jnp.exp(-capstan * turning_angles(u))
    pull = t_seg * u
    # the tendon pulls p_j back along its arriving segment and on along the leaving one
    leaving = jnp.concatenate([pull[:, 1:], jnp.zeros_like(pull[:, :1])], axis=1)
    forces = leaving - pull
    torques = rm.cross(offsets_world, forces)
    return forces, torques


def all_tendon_loads(
    state: RodState,
    offsets: jax.Array,
    anchors: jax.Array,
    base_position: jax.Array,
    base_directors: jax.Array,
    tensions: jax.Array,
    capstan: jax.Array | None = None,
) -> tuple[jax.Array, jax.Array]:
    """Sum of the loads of both tendons.

    Args:
      state: the rod (single).
      offsets: (2, 3, n) material offsets; anchors: (2, 3) anchor offsets in the base frame.
      base_position: (3,); base_directors: (3, 3).
      tensions: (2,) N, at the servo end.
      capstan: (2,) mu * sigma per tendon (channel friction), or None for frictionless.
    Returns:
      (element forces (3, n), element torques (3, n)), world frame.
    """
    forces = jnp.zeros_like(state.omega)
    torques = jnp.zeros_like(state.omega)
    for k in range(offsets.shape[0]):
        pts = tendon_points(state, offsets[k])
        anchor = anchor_point(base_position, base_directors, anchors[k])
        c = 0.0 if capstan is None else capstan[k]
        f, t = tendon_loads(pts, anchor, rm.matTvec(state.Q, offsets[k]), tensions[k], c)
        forces, torques = forces + f, torques + t
    return forces, torques


def drive(
    state: RodState,
    offsets: jax.Array,
    anchors: jax.Array,
    base_position: jax.Array,
    base_directors: jax.Array,
    rest_length: jax.Array,
    spool: jax.Array,
    stiffness: jax.Array,
    friction: Friction | None = None,
    stall_tension: jax.Array | None = None,
) -> tuple[jax.Array, jax.Array, jax.Array, ChannelState | None]:
    """Both tendons at once: their tensions and the loads they put on the rod.

    The same as `path_lengths` -> `tension` -> `all_tendon_loads`, computed on one set of
    segments for both tendons (a tendon axis beside the element axis), which is what the env
    runs every substep: the separate functions recompute the points and segment norms.

    Written on the rod's layout: every argument may carry trailing batch axes *B (the rod's
    batch-minor layout), or trailing axes of size 1 that broadcast over them.

    Args:
      state: the rod, at the configuration the loads are evaluated on (x (3, n+1, *B),
        Q (3, 3, n, *B)).
      offsets: (2, 3, n, *B) material offsets; anchors: (2, 3, *B) anchor offsets in the
        base frame.
      base_position: (3, *B); base_directors: (3, 3, *B).
      rest_length: (2, *B) natural lengths ell_0, m; spool: (2, *B) reeled-in lengths delta.
      stiffness: tendon stiffness k, (*B) or (2, *B), N/m.
      friction: channel friction (mu, friction_length and the channel's state before this
        substep), or None for frictionless.
      stall_tension: (*B) or (2, *B) N, the servo's torque limit over the spool radius: the
        servo end carries min(T, stall_tension); None: no limit. A position servo at its
        torque limit is back-driven, so the spool gives way until the tendon carries T_stall;
        `spool` stays the position it returns to once the load falls (the return taken as
        immediate, not speed-limited).
    Returns:
      (tensions at the servo end (2, *B) N, element forces (3, n, *B), element torques
      (3, n, *B), the channel's state after this substep (None without friction)).
    """
    # element axis 2 (after the component and tendon axes), any batch axes after it
    q = state.Q[:, :, None]  # (3, 3, 1, n, *B): broadcast over the tendon axis
    r = jnp.swapaxes(offsets, 0, 1)  # (3, 2, n, *B)
    arm = rm.matTvec(q, r)  # p_j - c_j, world, (3, 2, n, *B)
    centres = 0.5 * (state.x[:, 1:] + state.x[:, :-1])
    points = centres[:, None] + arm
    # spool exits: base + Q_base^T r_anchor, (3, 2, *B)
    exits = base_position[:, None] + sum(
        base_directors[i][:, None] * anchors[:, i][None] for i in range(3)
    )
    chain = jnp.concatenate([exits[:, :, None], points], axis=2)  # (3, 2, n + 1, *B)
    seg = chain[:, :, 1:] - chain[:, :, :-1]
    seg_len = rm.norm(seg)  # (2, n, *B); never zero (distinct elements)
    ell = jnp.sum(seg_len, axis=1)
    elastic = tension(ell, rest_length, spool, stiffness)
    tension_value = elastic if stall_tension is None else jnp.minimum(elastic, stall_tension)
    u = seg / seg_len
    t_seg = tension_value[:, None]
    channel = None
    if friction is not None:
        was = friction.channel
        slide = _slide(
            _path_before(seg_len), ell, rest_length, spool, stiffness, elastic, tension_value
        )
        sigma = friction_direction(was.sigma, slide - was.slide, friction.length)
        hold = holding_tension(was.hold, sigma[:, 0], tension_value)
        rate = friction.mu[:, None] * sigma * segment_turns(u, axis=2)
        t_seg = jnp.minimum(t_seg * jnp.exp(-jnp.cumsum(rate, axis=1)), hold[:, None])
        channel = ChannelState(sigma=sigma, slide=slide, hold=hold)
    pull = t_seg * u
    leaving = jnp.concatenate([pull[:, :, 1:], jnp.zeros_like(pull[:, :, :1])], axis=2)
    forces = leaving - pull
    torques = rm.cross(arm, forces)
    return tension_value, jnp.sum(forces, axis=1), jnp.sum(torques, axis=1), channel


def path_lengths(
    state: RodState,
    offsets: jax.Array,
    anchors: jax.Array,
    base_position: jax.Array,
    base_directors: jax.Array,
) -> jax.Array:
    """Current path length of each tendon, (2,) metres."""
    return jnp.stack(
        [
            path_length(
                tendon_points(state, offsets[k]),
                anchor_point(base_position, base_directors, anchors[k]),
            )
            for k in range(offsets.shape[0])
        ]
    )


def servo_step(spool: jax.Array, target: jax.Array, speed: jax.Array, dt) -> jax.Array:
    """Move the spools towards their targets at no more than `speed`, (2,) metres."""
    step = speed * dt
    return spool + jnp.clip(target - spool, -step, step)


def spool_target(command: jax.Array, max_pull: jax.Array) -> jax.Array:
    """Spool target of a command in [-1, 1]: -1 releases fully, +1 pulls max_pull, metres."""
    return 0.5 * (jnp.clip(command, -1.0, 1.0) + 1.0) * max_pull
