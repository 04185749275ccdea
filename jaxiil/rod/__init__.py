"""The discrete Cosserat rod (Gazzola et al. 2018) in JAX: pure functions over pytrees.

Array layout: components first, then nodes/elements, then batch axes (see `jaxiil.rod.math`).
"""

from jaxiil.rod.boundary import base_at_rest
from jaxiil.rod.contact import ContactResult
from jaxiil.rod.energy import kinetic_energy, total_energy
from jaxiil.rod.geometry import arc_length_positions, geometry, straight_rod
from jaxiil.rod.loads import tip_loads
from jaxiil.rod.stability import stable_dt
from jaxiil.rod.step import Scene, StepInfo, advance, advance_coupled, simulate, substep
from jaxiil.rod.types import (
    BasePose,
    ContactParams,
    Cylinders,
    Loads,
    Planes,
    RodParams,
    RodState,
    default_contact,
    stack_trees,
    unstack_tree,
)

__all__ = [
    "BasePose",
    "ContactParams",
    "ContactResult",
    "Cylinders",
    "Loads",
    "Planes",
    "RodParams",
    "RodState",
    "Scene",
    "StepInfo",
    "advance",
    "advance_coupled",
    "arc_length_positions",
    "base_at_rest",
    "default_contact",
    "geometry",
    "kinetic_energy",
    "simulate",
    "stable_dt",
    "stack_trees",
    "straight_rod",
    "substep",
    "tip_loads",
    "total_energy",
    "unstack_tree",
]
