"""Free vibration against beam theory, and energy bookkeeping of the integrator."""

import jax
import jax.numpy as jnp
import numpy as np

from jaxiil.rod.boundary import base_at_rest
from jaxiil.rod.energy import total_energy
from jaxiil.rod.geometry import straight_rod
from jaxiil.rod.step import Scene

from .conftest import AREA, RADIUS, RHO, SECOND_MOMENT, run

E, L = 1e6, 0.3


def plucked_rod(n, damping):
    """A clamped horizontal rod, no gravity, with the first-mode-like velocity v_z ~ (s/L)^2."""
    params, state = straight_rod(
        n,
        L,
        RADIUS,
        RHO,
        E,
        E / 3,
        direction=(1, 0, 0),
        normal=(0, 0, 1),
        damping=damping,
        gravity=(0, 0, 0),
    )
    s = np.linspace(0, L, n + 1)
    v = np.zeros((3, n + 1))
    v[2] = 0.05 * (s / L) ** 2
    return params, state.replace(v=jnp.asarray(v, state.v.dtype))


def test_first_bending_frequency(x64):
    params, state = plucked_rod(40, 0.0)
    dt, save_every, n_saves = 1e-4, 50, 800  # 4 s, ~4.5 periods
    scene = Scene(params=params, dt=jnp.asarray(dt), base=base_at_rest(state))
    _, saved, _ = run(scene, state, n_saves, save_every)
    z = np.asarray(saved.x[:, 2, -1])
    t = (np.arange(n_saves) + 1) * dt * save_every
    # upward zero crossings, linearly interpolated
    idx = np.nonzero((z[:-1] < 0) & (z[1:] >= 0))[0]
    crossings = t[idx] - z[idx] * (t[idx + 1] - t[idx]) / (z[idx + 1] - z[idx])
    measured = (len(crossings) - 1) / (crossings[-1] - crossings[0])
    theory = 1.875104**2 * np.sqrt(E * SECOND_MOMENT / (RHO * AREA * L**4)) / (2 * np.pi)
    assert len(crossings) >= 3
    assert abs(measured / theory - 1) < 0.03


def test_undamped_energy_drift_below_one_percent_over_one_second(x64):
    params, state = plucked_rod(20, 0.0)
    scene = Scene(params=params, dt=jnp.asarray(1e-4), base=base_at_rest(state))
    _, saved, _ = run(scene, state, 100, 100)
    energy = np.asarray(jax.vmap(total_energy, in_axes=(None, 0, None))(params, saved, scene.base))
    e0 = float(total_energy(params, state, scene.base))
    assert e0 > 0
    assert np.max(np.abs(energy - e0)) / e0 < 0.01


def test_damped_energy_never_rises(x64):
    params, state = plucked_rod(20, 3.0)
    # with gravity too, so that potential and kinetic energy trade
    params = params.replace(gravity=jnp.asarray([0.0, 0.0, -9.81]))
    scene = Scene(params=params, dt=jnp.asarray(1e-4), base=base_at_rest(state))
    _, saved, _ = run(scene, state, 200, 20)
    energy = np.concatenate(
        [
            [float(total_energy(params, state, scene.base))],
            np.asarray(jax.vmap(total_energy, in_axes=(None, 0, None))(params, saved, scene.base)),
        ]
    )
    rises = np.diff(energy)
    assert np.max(rises) <= 1e-9 * np.max(np.abs(energy))
    assert energy[-1] < energy[0]
