"""Position Verlet for the rod (the scheme PyElastica's PositionVerlet implements).

One substep of length dt: a kinematic half step (x += v dt/2, Q <- exp(-[w dt/2]x) Q), forces
at the midpoint configuration, a full dynamic step (v += dt f / m, w += dt e J^-1 tau: the
angular momentum of an element is J w / e, Gazzola et al. 2018 eq. 2.14), the damping decay,
and another kinematic half step.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from jaxiil.rod import math as rm
from jaxiil.rod.types import RodParams, RodState


def kinematic_half(state: RodState, half_dt) -> RodState:
    """Advance positions and directors by half_dt at the current velocities."""
    return state.replace(
        x=state.x + half_dt * state.v,
        Q=rm.rotate_directors(state.Q, half_dt * state.omega),
    )


def dynamic(
    params: RodParams, state: RodState, forces: jax.Array, torques: jax.Array, dilatation, dt
) -> RodState:
    """Update velocities from node forces (3, n+1, *B) and material torques (3, n, *B)."""
    return state.replace(
        v=state.v + dt * forces / params.node_mass,
        omega=state.omega + dt * dilatation * torques / params.inertia,
    )


def damp(params: RodParams, state: RodState, dt) -> RodState:
    """Exact decay of the free velocities over dt: v, w <- exp(-nu dt) v, w.

    Applying the linear damper analytically (as PyElastica's AnalyticalLinearDamper does)
    keeps it stable for any rate nu, where an explicit -nu m v force would need nu dt < 2.
    """
    decay = jnp.exp(-params.damping * dt)
    return state.replace(v=state.v * decay, omega=state.omega * decay)
