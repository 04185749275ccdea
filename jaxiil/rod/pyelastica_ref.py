"""The same rod in PyElastica 1.0, as the reference for cross-checks and the benchmark.

Needs the `[bench]` extra (`pip install -e ".[bench]"`). This is the only place where the
(3, n) arrays of PyElastica meet jaxiil; it builds the rod the way `straight_rod` does
(PyElastica's own factory), clamps it with `OneEndFixedBC` (node 0 and element 0 rigidly, as
jaxiil's `rigid_clamp=True`), damps it with `AnalyticalLinearDamper(uniform_damping_constant)`
(the same exp(-nu dt) decay), and steps it with `PositionVerlet`.
"""

from __future__ import annotations

import numpy as np


def available() -> bool:
    try:
        import elastica  # noqa: F401
    except ImportError:
        return False
    return True


class ReferenceRod:
    """A clamped rod in PyElastica with gravity, damping, a tip torque and optional cylinder.

    Args:
      n_elem, length, radius, density, youngs_modulus, shear_modulus: as `straight_rod`.
      direction, normal: rod direction and d1.
      damping: nu, 1/s (0: none).
      dt: substep, s.
      gravity: m/s^2.
      tip_torque: world-frame torque on the last element, N m (None: none).
      cylinder: dict(center, axis, radius, length, k, nu) for RodCylinderContact, or None.
    """

    def __init__(
        self,
        n_elem,
        length,
        radius,
        density,
        youngs_modulus,
        shear_modulus,
        direction=(0.0, 0.0, -1.0),
        normal=(1.0, 0.0, 0.0),
        damping=0.0,
        dt=1e-4,
        gravity=(0.0, 0.0, -9.81),
        tip_torque=None,
        cylinder=None,
    ):
        import elastica as ea

        class _Sim(ea.BaseSystemCollection, ea.Constraints, ea.Forcing, ea.Damping, ea.Contact):
            pass

        self.sim = _Sim()
        self.rod = ea.CosseratRod.straight_rod(
            n_elem,
            np.zeros(3),
            np.asarray(direction, float),
            np.asarray(normal, float),
            length,
            radius,
            density,
            youngs_modulus=youngs_modulus,
            shear_modulus=shear_modulus,
        )
        self.sim.append(self.rod)
        self.sim.constrain(self.rod).using(
            ea.OneEndFixedBC, constrained_position_idx=(0,), constrained_director_idx=(0,)
        )
        if np.any(np.asarray(gravity) != 0.0):
            self.sim.add_forcing_to(self.rod).using(
                ea.GravityForces, acc_gravity=np.asarray(gravity, float)
            )
        if tip_torque is not None:
            self.sim.add_forcing_to(self.rod).using(
                _TipTorque, torque=np.asarray(tip_torque, float)
            )
        if damping > 0.0:
            self.sim.dampen(self.rod).using(
                ea.AnalyticalLinearDamper, uniform_damping_constant=damping, time_step=dt
            )
        if cylinder is not None:
            body = ea.Cylinder(
                start=np.asarray(cylinder["center"], float)
                - 0.5 * cylinder["length"] * np.asarray(cylinder["axis"], float),
                direction=np.asarray(cylinder["axis"], float),
                normal=_perpendicular(cylinder["axis"]),
                base_length=cylinder["length"],
                base_radius=cylinder["radius"],
                density=1e3,
            )
            self.sim.append(body)
            self.sim.constrain(body).using(
                ea.OneEndFixedBC, constrained_position_idx=(0,), constrained_director_idx=(0,)
            )
            self.sim.detect_contact_between(self.rod, body).using(
                ea.RodCylinderContact, k=cylinder["k"], nu=cylinder["nu"]
            )
        self.sim.finalize()
        self.stepper = ea.PositionVerlet()
        self.dt = np.float64(dt)
        self.time = np.float64(0.0)

    def run(self, n_steps: int) -> None:
        for _ in range(n_steps):
            self.time = self.stepper.step(self.sim, self.time, self.dt)

    @property
    def positions(self) -> np.ndarray:
        """Node positions in jaxiil's layout, (3, n+1)."""
        return np.array(self.rod.position_collection)


def _perpendicular(axis) -> np.ndarray:
    a = np.asarray(axis, float)
    trial = np.array([1.0, 0.0, 0.0]) if abs(a[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    p = trial - np.dot(trial, a) * a / np.dot(a, a)
    return p / np.linalg.norm(p)


if available():
    import elastica as _ea

    class _TipTorque(_ea.NoForces):
        """A constant world-frame torque on the last element (PyElastica's torques are in
        the material frame, hence the product with that element's directors)."""

        def __init__(self, torque):
            super().__init__()
            self.torque = torque

        def apply_torques(self, system, time=0.0):
            system.external_torques[:, -1] += system.director_collection[:, :, -1] @ self.torque
