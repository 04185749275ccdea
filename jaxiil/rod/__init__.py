"""The discrete Cosserat rod (Gazzola et al. 2018) in JAX: pure functions over pytrees.

Array layout: components first, then nodes/elements, then batch axes (see `jaxiil.rod.math`).
"""

from jaxiil.rod.boundary import base_at_rest
from jaxiil.rod.contact import ContactResult
from jaxiil.rod.energy import kinetic_energy
from jaxiil.rod.energy import total_energy
from jaxiil.rod.geometry import arc_length_positions
from jaxiil.rod.geometry import geometry
from jaxiil.rod.geometry import straight_rod
from jaxiil.rod.loads import tip_loads
from jaxiil.rod.stability import stable_dt
from jaxiil.rod.step import Scene
from jaxiil.rod.step import StepInfo
from jaxiil.rod.step import advance
from jaxiil.rod.step import simulate
from jaxiil.rod.step import substep
from jaxiil.rod.types import BasePose
from jaxiil.rod.types import ContactParams
from jaxiil.rod.types import Cylinders
from jaxiil.rod.types import Loads
from jaxiil.rod.types import Planes
from jaxiil.rod.types import RodParams
from jaxiil.rod.types import RodState
from jaxiil.rod.types import default_contact
from jaxiil.rod.types import stack_trees
from jaxiil.rod.types import unstack_tree

__all__ = [
    "BasePose", "ContactParams", "ContactResult", "Cylinders", "Loads", "Planes", "RodParams",
    "RodState", "Scene", "StepInfo", "advance", "arc_length_positions", "base_at_rest",
    "default_contact", "geometry", "kinetic_energy", "simulate", "stable_dt", "stack_trees",
    "straight_rod", "substep", "tip_loads", "total_energy", "unstack_tree",
]
