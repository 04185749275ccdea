"""The largest stable substep of a rod, estimated from its fastest modes.

Position Verlet is stable while dt * omega_max < 2. The fastest modes of the discrete rod are
the zig-zag modes of one element length l^ (Gazzola et al. 2018 discuss the same CFL-type
limit):
- axial (and, slower, shear) waves: omega = 2 sqrt(E / rho) / l^;
- element rotation, resisted by bending on both sides and by shear:
  omega^2 = 4 E / (rho l^2) + 4 alpha_c G / (rho r^2)   (A / I = 4 / r^2);
- contact: omega^2 = k / (rho A), added to the translational modes.
For the reference arm (n = 20, L = 0.3 m, r = 12 mm, E = 1 MPa) this gives 4.1e-4 s; at
n = 100 it gives 9.9e-5 s, so dt = 1e-4 is just unstable there, as PyElastica finds out by
blowing up. A safety factor of 0.9 covers the coupling between the modes.
"""

from __future__ import annotations

import numpy as np

from jaxiil.rod.types import ContactParams, RodParams

SAFETY = 0.9


def stable_dt(params: RodParams, contact: ContactParams | None = None) -> float:
    """Estimated largest stable dt of the stiffest rod in `params` (any batch), seconds."""
    lengths = np.asarray(params.rest_lengths)
    area_density = np.asarray(params.element_mass) / lengths  # rho A
    axial = np.asarray(params.shear_stiffness)[2] / area_density  # E / rho
    shear = np.asarray(params.shear_stiffness)[0] / area_density  # alpha_c G / rho
    radius = np.asarray(params.radius)
    w_axial_sq = 4.0 * axial / lengths**2
    if contact is not None:
        w_axial_sq = w_axial_sq + float(np.max(np.asarray(contact.stiffness))) / area_density
    w_rot_sq = 4.0 * axial / lengths**2 + 4.0 * shear / radius**2
    omega_max = float(np.sqrt(np.max(np.maximum(w_axial_sq, w_rot_sq))))
    return SAFETY * 2.0 / omega_max
