"""`jaxiil gap diagnose`: where the sim-to-real gap lies, which effect explains it, how far.

Given trial logs (a real arm's or the reality model's):

1. replay every trial's actions in the nominal simulator from the same initial state and
   measure the gap, the geodesic angle between the logged and the simulated orientation of
   each IMU at each control step;
2. where: the gap broken down by sensor, by axis (the error rotation's components in the
   sensor frame), by regime (free vs contact, static vs moving, low vs high frequency) and by
   action (`where_breakdown`);
3. which: every candidate effect is fitted on a train split of the trials and scored by the gap
   on the held-out trials (`fit_effect`):
   - imu_misalignment: closed form, each sensor's rotation as the chordal mean (rotation
     averaging: the SVD projection of the summed relative rotations);
   - sensor_latency: a line search over a fine grid of delays (post-processing, cheap);
   - imu_filter: Gauss-Newton on each gyroscope's bias vector through the Madgwick filter
     (a search: the Jacobian by finite differences, the filter is not differentiated);
   - the simulated effects (tendon_friction, tendon_slack, actuator_latency, base_lag,
     stiffness, damping, precurvature, imu_mass): a batched coarse sweep of the magnitude
     (vmapped over magnitudes x trials, every replay cached), a parabola through the best
     three, a finer local sweep on the best-ranked, then (`grad_steps` > 0) a gradient fit
     through the differentiable simulator (`gradfit`: Adam on the magnitude in a bounded
     trust interval, kept only when it lowers the replayed train loss). The
     pre-curvature's direction comes from the trials' rest offsets, its signed magnitude
     from the sweep.
   The fit minimises the mean squared geodesic angle (smooth); the score is the mean angle.
4. the candidates ranked by held-out gap, the best ones combined greedily (each added only
   when it cuts the held-out gap by `MIN_GAIN` more), and bootstrap uncertainties over trials
   for the fitted values and the gaps.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import jax
import jax.numpy as jnp
import numpy as np

from jaxiil.errors import InputError
from jaxiil.reality import gradfit, model, rotations, sensing
from jaxiil.reality.effect_params import EffectParams, nominal_effects, scalar_of, with_scalar
from jaxiil.reality.effects import NAMES, SPECS
from jaxiil.reality.replay import Simulator, TrialSet

# non-zero sweep values of the simulated effects, CLI units (0, the nominal, is always in)
GRIDS: dict[str, tuple[float, ...]] = {
    # each spans its plausible range and a little beyond (docs/reality.md)
    "tendon_friction": (0.08, 0.16, 0.24, 0.35),
    "tendon_slack": (1.2, 2.5, 3.8, 5.5),
    "actuator_latency": (40.0, 80.0, 120.0, 165.0),
    "base_lag": (0.2, 0.4, 0.6, 0.9),
    "stiffness": (-0.45, -0.2, 0.2, 0.4, 0.65),
    "damping": (-0.7, -0.35, 0.7, 1.4, 2.3),
    "precurvature": (-1.6, -1.0, -0.4, 0.4, 1.0, 1.6),  # signed, along the estimated direction
    "imu_mass": (2.0, 4.0, 6.0, 9.0),
}
LATENCY_GRID_MS = tuple(float(v) for v in np.arange(0.0, 401.0, 10.0))
MIN_GAIN = 0.1  # a combination grows only when the held-out gap falls by 10 % more
MAX_COMBINED = 3  # default: a diagnosis names at most three effects (`--max-combined`)
POOL_GAIN = 0.05  # a candidate for the combination explains at least 5 % of the gap alone
REFINE_TOP = 2  # a finer sweep (and gradient steps) on this many best-ranked candidates
BOOTSTRAP = 200


@dataclass
class Fit:
    """One candidate's fit.

    Attributes:
      effect: name; fitted: the scalar in CLI units; params: the fitted EffectParams (the
      combination so far plus this effect); train_loss: mean squared angle, rad^2;
      gap_after_deg: held-out mean angle; per_trial_after: (n_test,) deg; per_sensor_after:
      (4,) deg; method: how it was fitted; samples: bootstrap replicates of `fitted`.
    """

    effect: str
    fitted: float
    params: EffectParams
    train_loss: float
    gap_after_deg: float
    per_trial_after: np.ndarray
    per_sensor_after: np.ndarray
    method: str
    samples: list = field(default_factory=list)
    signed: float = 0.0
    base_dir: EffectParams | None = None
    curvature: float = 0.0
    span: float = 0.0


# ---- gap measures -----------------------------------------------------------------------------
def angles_deg(sim_obs: np.ndarray, real_obs: np.ndarray) -> np.ndarray:
    """Geodesic angle per step and sensor, degrees, (..., K, 4)."""
    return rotations.np_geodesic_deg(sim_obs, real_obs)


def trial_gaps(angles: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Mean angle of each trial over its logged steps and sensors, (N,)."""
    m = mask[..., None].astype(float)
    return (angles * m).sum(axis=(-1, -2)) / (m.sum(axis=(-1, -2)) * 1.0)


def sensor_gaps(angles: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Mean angle of each sensor over the trials' logged steps, (4,)."""
    m = mask[..., None].astype(float)
    return (angles * m).sum(axis=(0, 1)) / m.sum(axis=(0, 1))


def _loss(angles_rad2: np.ndarray, mask: np.ndarray) -> np.ndarray:
    m = mask[..., None].astype(float)
    return (angles_rad2 * m).sum(axis=(-1, -2)) / m.sum(axis=(-1, -2))


# ---- the breakdown ----------------------------------------------------------------------------
def where_breakdown(trials: TrialSet, sim_obs: np.ndarray, contact: np.ndarray) -> dict:
    """The nominal gap broken down (all trials).

    Args:
      sim_obs: (N, K, 4, 3, 3) the nominal replay; contact: (N, K) the replay's contact per step.
    Returns:
      dict (JSON-able): overall, by_sensor, by_axis, by_regime, by_action, by_trial.
    """
    real = trials.obs
    mask = trials.mask
    ang = angles_deg(sim_obs, real)  # (N, K, 4)
    err = np.degrees(rotations.np_log(np.swapaxes(sim_obs, -1, -2) @ real))  # (N, K, 4, 3)

    def mean_over(sel):
        sel = sel & mask
        if not sel.any():
            return None
        return float(ang[sel].mean())

    # obs k comes after action k - 1: regimes and actions of the step that led to it
    prev = np.zeros_like(mask)
    prev[:, 1:] = True
    in_contact = np.zeros_like(mask)
    in_contact[:, 1:] = contact[:, :-1]
    motion = np.zeros(mask.shape)
    motion[:, 1:] = angles_deg(real[:, :-1], real[:, 1:]).max(axis=-1)
    moving = motion > 1.0  # deg per control step (5 deg/s at 5 Hz): the arm is moving
    a = np.zeros_like(trials.actions)
    a[:, 1:] = trials.actions[:, :-1]
    a[:, 0] = -1.0
    a[:, 0, 2:] = 0.0
    base_moving = np.abs(a[..., 2:]).max(axis=-1) > 0.2
    # low vs high frequency: a 1 s moving average of the error rotation vector vs the rest
    # (no longer than the trial: np.convolve's "same" output has the longer input's length)
    win = min(max(1, int(round(1.0 / trials.cfg.task.control_dt))), err.shape[1])
    kernel = np.ones(win) / win
    # a centred average, renormalised at the trial's ends (a constant is all low frequency)
    norm = np.convolve(np.ones(err.shape[1]), kernel, mode="same")
    low = np.apply_along_axis(lambda v: np.convolve(v, kernel, mode="same") / norm, 1, err)
    high = err - low
    m4 = mask[..., None]

    def rms(v):
        return float(np.sqrt((np.sum(v * v, axis=-1) * m4).sum() / m4.sum()))

    return {
        "overall_deg": float(ang[mask].mean()),
        "by_sensor_deg": [float(v) for v in sensor_gaps(ang, mask)],
        "by_axis_rms_deg": {
            axis: [float(np.sqrt((err[..., s, i] ** 2)[mask].mean())) for s in range(4)]
            for i, axis in enumerate(("x", "y", "z"))
        },
        "by_regime_deg": {
            "free": mean_over(~in_contact & prev),
            "contact": mean_over(in_contact),
            "static": mean_over(~moving & prev),
            "moving": mean_over(moving),
            "low_frequency_rms": rms(low),
            "high_frequency_rms": rms(high),
        },
        "by_action_deg": {
            "at_rest (first step)": mean_over(~prev),
            "tendon 1 pulling": mean_over((a[..., 0] > 0) & prev),
            "tendon 2 pulling": mean_over((a[..., 1] > 0) & prev),
            "tendons released": mean_over((a[..., 0] <= 0) & (a[..., 1] <= 0) & prev),
            "base moving": mean_over(base_moving & prev),
            "base still": mean_over(~base_moving & prev),
        },
        "steps": {
            "contact": int((in_contact & mask).sum()),
            "moving": int((moving & mask).sum()),
            "total": int(mask.sum()),
        },
        "by_trial_deg": {
            name: float(g) for name, g in zip(trials.names, trial_gaps(ang, mask), strict=True)
        },
    }


# ---- the diagnosis ----------------------------------------------------------------------------
class Diagnosis:
    """The fitting machinery over one TrialSet (see the module docstring).

    Args:
      trials: the TrialSet; sim: a Simulator over it (its cache may be shared across calls);
      train, test: trial indices; grad_steps: gradient steps after each sweep;
      candidates: the effects to consider (default all); progress: callable(str) or None.
    """

    def __init__(
        self,
        trials: TrialSet,
        sim: Simulator,
        train: list[int],
        test: list[int],
        grad_steps: int = 0,
        candidates: tuple[str, ...] = NAMES,
        progress=None,
    ):
        self.trials, self.sim = trials, sim
        self.train, self.test = list(train), list(test)
        self.grad_steps = int(grad_steps)
        self.candidates = tuple(candidates)
        self.progress = progress or (lambda msg: None)
        h, sdt = sim.history_length, sim.sample_dt
        self._sense = jax.jit(
            jax.vmap(lambda fx, r0, raw, ori: sensing.sense_sequence(fx, r0, raw, ori, sdt, h))
        )
        self.grad_traces: dict = {}  # effect -> the gradient fit's iterates (the report's)

    # -- replays ----------------------------------------------------------------------------
    def replay(self, fx: EffectParams, idx: list[int]) -> list[dict]:
        return self.sim.run([(i, fx) for i in idx])

    def streams(self, fx: EffectParams, idx: list[int]) -> list[dict]:
        """Exact IMU streams of the physics of fx (its sensing effects do not change them)."""
        return self.replay(physics_only(fx), idx)

    def obs_of(self, fx: EffectParams, idx: list[int]) -> np.ndarray:
        """What the logs would hold under fx: its physics replayed, then its sensing."""
        return self.sensed([fx] * len(idx), self.streams(fx, idx))

    def sensed(self, fxs: list[EffectParams], streams: list[dict]) -> np.ndarray:
        """Sensing effects on exact streams: one (K, 4, 3, 3) per (effects, stream) pair."""
        fx = model.stack_effects(fxs)
        out = self._sense(
            fx,
            jnp.asarray(np.stack([s["r0"] for s in streams])),
            jnp.asarray(np.stack([s["raw_true"] for s in streams])),
            jnp.asarray(np.stack([s["orientations"] for s in streams])),
        )
        return np.asarray(out, np.float64)

    def score(self, obs: np.ndarray, idx: list[int]) -> tuple[np.ndarray, np.ndarray]:
        """(per-trial mean angle (n,), per-sensor (4,)) in degrees against the logs."""
        ang = angles_deg(obs, self.trials.obs[idx])
        return trial_gaps(ang, self.trials.mask[idx]), sensor_gaps(ang, self.trials.mask[idx])

    def train_losses(self, obs: np.ndarray, idx: list[int]) -> np.ndarray:
        ang = np.radians(angles_deg(obs, self.trials.obs[idx]))
        return _loss(ang**2, self.trials.mask[idx])

    def _finish(self, name, value, params, method, samples=(), train_loss=None, **extra) -> Fit:
        if train_loss is None:
            obs_tr = self.obs_of(params, self.train)
            train_loss = float(self.train_losses(obs_tr, self.train).mean())
        per_trial, per_sensor = self.score(self.obs_of(params, self.test), self.test)
        return Fit(
            effect=name,
            fitted=float(value),
            params=params,
            train_loss=float(train_loss),
            gap_after_deg=float(per_trial.mean()),
            per_trial_after=per_trial,
            per_sensor_after=per_sensor,
            method=method,
            samples=list(samples),
            **extra,
        )

    # -- the candidates -----------------------------------------------------------------------
    def fit_many(self, names, base: EffectParams) -> list[Fit]:
        """Fit several effects on top of `base`, their replays batched together."""
        sim_names = [n for n in names if SPECS[n].simulated]
        plans = {n: self._plan(n, base) for n in sim_names}
        self.sim.run(
            [(i, physics_only(p)) for n in sim_names for p in plans[n][1] for i in self.train]
        )
        sweeps = {n: self._sweep(n, plans[n]) for n in sim_names}
        self.sim.run([(i, physics_only(s["params"])) for s in sweeps.values() for i in self.test])
        fits = []
        for n in names:
            self.progress(f"fit {n}")
            if n in sweeps:
                s = sweeps.pop(n)
                fits.append(self._finish(n, **s))
            else:
                fits.append(self.fit_effect(n, base))
        return fits

    def fit_effect(self, name: str, base: EffectParams) -> Fit:
        """Fit one effect on top of `base` (the combination so far) on the train trials."""
        if name == "imu_misalignment":
            return self._fit_misalignment(base)
        if name == "sensor_latency":
            return self._fit_latency(base)
        if name == "imu_filter":
            return self._fit_filter(base)
        s = self._sweep(name, self._plan(name, base))
        return self._finish(name, **s)

    def _fit_misalignment(self, base: EffectParams) -> Fit:
        obs = self.obs_of(base, self.train)
        real = self.trials.obs[self.train]
        mask = self.trials.mask[self.train]

        def mounts(sel):
            rel = np.swapaxes(obs[sel], -1, -2) @ real[sel]  # (n, K, 4, 3, 3) R_sim^T R_real
            rel = (rel * mask[sel][..., None, None, None]).sum(axis=(0, 1))
            return rotations.np_project_so3(rel)

        def value(delta):
            mount = np.asarray(base.mount, np.float64) @ delta
            return float(np.degrees(np.linalg.norm(rotations.np_log(mount), axis=-1)).mean())

        delta = mounts(np.arange(len(self.train)))
        params = base.replace(mount=jnp.asarray(np.asarray(base.mount) @ delta, jnp.float32))
        rng = np.random.default_rng(0)
        n = len(self.train)
        samples = [value(mounts(rng.integers(0, n, n))) for _ in range(BOOTSTRAP)]
        return self._finish(
            "imu_misalignment", value(delta), params, "closed form (rotation averaging)", samples
        )

    def _fit_latency(self, base: EffectParams) -> Fit:
        streams_tr = self.streams(base, self.train)
        grid = LATENCY_GRID_MS
        fxs, st = [], []
        for v in grid:
            for s in streams_tr:
                fxs.append(with_scalar(base, "sensor_latency", v))
                st.append(s)
        obs = self.sensed(fxs, st).reshape(len(grid), len(self.train), *streams_tr[0]["obs"].shape)
        per = np.stack([self.train_losses(o, self.train) for o in obs])  # (G, n_train)
        value = _refine(np.asarray(grid), per.mean(axis=1))
        samples = _bootstrap_grid(np.asarray(grid), per)
        params = with_scalar(base, "sensor_latency", value)
        return self._finish("sensor_latency", value, params, "line search", samples)

    def _fit_filter(self, base: EffectParams) -> Fit:
        streams = self.streams(base, self.train)
        real = self.trials.obs[self.train]
        mask = self.trials.mask[self.train]

        def with_bias(bias):
            return base.replace(
                filter_on=jnp.ones(()),
                noise=jnp.zeros(()),
                gyro_bias=jnp.asarray(bias, jnp.float32),
            )

        def residuals(bias: np.ndarray, sel) -> np.ndarray:
            obs = self.sensed([with_bias(bias)] * len(sel), [streams[i] for i in sel])
            return rotations.np_log(np.swapaxes(obs, -1, -2) @ real[sel])  # (n, K, 4, 3)

        def gauss_newton(sel, bias, iters=2):
            step = math.radians(0.2)
            m = mask[sel][..., None, None, None]
            for _ in range(iters):
                r0 = residuals(bias, sel)
                jac = []
                for j in range(3):
                    b = bias.copy()
                    b[:, j] += step
                    jac.append((residuals(b, sel) - r0) / step)
                jac = np.stack(jac, axis=-1)  # (n, K, 4, 3 residual, 3 parameter)
                jtj = np.einsum("nksrp,nksrq->spq", jac * m, jac)
                jtr = np.einsum("nksrp,nksr->sp", jac * m, r0)
                bias = bias - np.linalg.solve(jtj + 1e-9 * np.eye(3), jtr[..., None])[..., 0]
            return bias

        n = len(self.train)
        bias = gauss_newton(list(range(n)), np.asarray(base.gyro_bias, np.float64))
        rng = np.random.default_rng(0)
        samples = []
        for _ in range(10):
            b = gauss_newton(list(rng.integers(0, n, n)), bias.copy(), iters=1)
            samples.append(float(np.degrees(np.linalg.norm(b, axis=-1)).mean()))
        value = float(np.degrees(np.linalg.norm(bias, axis=-1)).mean())
        return self._finish(
            "imu_filter", value, with_bias(bias), "Gauss-Newton on the gyro biases", samples
        )

    def _direction(self, base: EffectParams) -> EffectParams:
        """base with a (tiny) pre-curvature along the direction of the trials' rest offsets."""
        obs = self.obs_of(base, self.train)[:, 0]  # (n, 4, 3, 3) at rest
        w = rotations.np_log(np.swapaxes(obs, -1, -2) @ self.trials.obs[self.train][:, 0])
        v = w[..., :2].sum(axis=(0, 1))
        u = v / np.linalg.norm(v) if np.linalg.norm(v) > 1e-9 else np.array([1.0, 0.0])
        return base.replace(precurvature=jnp.asarray(1e-6 * u, jnp.float32))

    def _plan(self, name: str, base: EffectParams):
        """(base with the effect's direction, the sweep's params, the grid) of one effect."""
        signed = name == "precurvature"
        base_dir = self._direction(base) if signed else base
        start = 0.0 if signed else scalar_of(base, name)
        lo, hi = SPECS[name].allowed
        if signed:
            lo = -hi
        grid = np.clip(np.array(sorted({0.0, *GRIDS[name]})) + start, lo, hi)
        grid = np.array(sorted(set(grid.tolist())))
        return base_dir, [with_scalar(base_dir, name, v) for v in grid], grid

    def _sweep(self, name: str, plan) -> dict:
        """The swept magnitude, refined (parabola, then gradient steps); kwargs of _finish."""
        base_dir, params, grid = plan
        lo, hi = SPECS[name].allowed
        if name == "precurvature":
            lo = -hi
        jobs = [(i, p) for p in params for i in self.train]
        res = self.sim.run([(i, physics_only(p)) for i, p in jobs])
        obs = self.sensed([p for _, p in jobs], res)
        obs = obs.reshape(len(grid), len(self.train), *obs.shape[1:])
        per = np.stack([self.train_losses(o, self.train) for o in obs])  # (G, n_train)
        mean = per.mean(axis=1)
        value = float(np.clip(_refine(grid, mean), lo, hi))
        method = "sweep + parabola"
        # the parabola's loss at its vertex, a prediction (the replay comes with the test's)
        loss = _parabola_value(grid, mean, value)
        return {
            "value": abs(value) if name == "precurvature" else value,
            "params": with_scalar(base_dir, name, value),
            "method": method,
            "samples": [
                abs(s) if name == "precurvature" else s for s in _bootstrap_grid(grid, per)
            ],
            "train_loss": loss,
            "signed": value,
            "base_dir": base_dir,
            "curvature": _curvature(grid, mean),
            "span": float(grid[-1] - grid[0]),
        }

    def refine_locally(self, fit: Fit) -> Fit:
        """A second, finer sweep of a simulated effect around its fitted value.

        Three points a third of the way to the coarse grid's neighbours, a parabola through
        them, and the best of the parabola's vertex and the three points by the replayed train
        loss (the coarse parabola is only as good as the loss is quadratic over the grid).
        """
        name = fit.effect
        if not SPECS[name].simulated or fit.base_dir is None:
            return fit
        lo, hi = SPECS[name].allowed
        if name == "precurvature":
            lo = -hi
        v = fit.signed
        delta = fit.span / 12.0
        points = np.clip(np.array([v - delta, v, v + delta]), lo, hi)
        points = np.array(sorted(set(points.tolist())))
        params = [with_scalar(fit.base_dir, name, p) for p in points]
        jobs = [(i, p) for p in params for i in self.train]
        res = self.sim.run([(i, physics_only(p)) for i, p in jobs])
        obs = self.sensed([p for _, p in jobs], res)
        obs = obs.reshape(len(points), len(self.train), *obs.shape[1:])
        per = np.stack([self.train_losses(o, self.train) for o in obs])
        mean = per.mean(axis=1)
        vertex = float(np.clip(_refine(points, mean), lo, hi)) if len(points) == 3 else v
        best = float(points[int(np.argmin(mean))])
        # the gradient fit's first (Newton) step uses the curvature near the minimum: the
        # coarse grid's parabola spans most of the range, where the loss is not quadratic
        curvature = _curvature(points, mean) if len(points) == 3 else fit.curvature
        extra = dict(base_dir=fit.base_dir, curvature=curvature, span=fit.span)

        def finish(value):
            p = with_scalar(fit.base_dir, name, value)
            self.sim.run([(i, physics_only(p)) for i in self.train + self.test])
            shown = abs(value) if name == "precurvature" else value
            return self._finish(
                name, shown, p, "sweep + parabola + local sweep", fit.samples, None,
                signed=value, **extra,
            )  # fmt: skip

        out = finish(vertex)
        if out.train_loss > mean.min():
            out = finish(best)
        return out

    def refine_by_gradient(self, fit: Fit) -> Fit:
        """A gradient fit through the simulator of a simulated, differentiable effect.

        Sign-adaptive steps on the magnitude (`gradfit.fit_magnitude`) from the sweep's value,
        the first a Newton step with the sweep's curvature, inside a trust interval of a sixth
        of the coarse grid's span either side (twice the local sweep's spacing); the best
        iterate is replayed and kept only if its replayed train loss is below the sweep's.
        """
        name = fit.effect
        if not (SPECS[name].simulated and SPECS[name].differentiable) or self.grad_steps < 1:
            return fit
        if fit.base_dir is None:
            return fit
        bounds = trust_interval(name, fit.signed, fit.span)
        t, idx = self.trials, self.train
        batch = gradfit.make_batch(
            t.actions[idx], t.object_xy[idx], t.object_yaw[idx], t.obs[idx], t.mask[idx]
        )
        self.progress(f"gradient fit of {name} ({self.grad_steps} steps)")
        found = gradfit.fit_magnitude(
            self.sim.env,
            fit.base_dir,
            name,
            fit.signed,
            bounds,
            batch,
            self.grad_steps,
            curvature=fit.curvature,
            progress=self.progress,
        )
        self.grad_traces[name] = {
            "values": found.values,
            "train_loss_rad2": found.losses,
            "gradients": found.grads,
            "bounds": list(bounds),
        }
        if found.value == fit.signed:
            return fit
        params = with_scalar(fit.base_dir, name, found.value)
        self.sim.run([(i, physics_only(params)) for i in self.train + self.test])
        cand = self._finish(
            name,
            abs(found.value) if name == "precurvature" else found.value,
            params,
            fit.method + " + gradient",
            fit.samples,
            None,
            signed=found.value,
            base_dir=fit.base_dir,
            curvature=fit.curvature,
            span=fit.span,
        )
        return cand if cand.train_loss < fit.train_loss else fit


def trust_interval(name: str, value: float, span: float) -> tuple[float, float]:
    """The gradient fit's bounds: value +- span / 6, inside the effect's allowed range."""
    lo, hi = SPECS[name].allowed
    if name == "precurvature":
        lo = -hi
    half = span / 6.0
    return max(lo, value - half), min(hi, value + half)


def _parabola_value(grid: np.ndarray, loss: np.ndarray, x: float) -> float:
    j = int(np.clip(np.argmin(loss), 1, len(grid) - 2))
    coef = np.polyfit(grid[j - 1 : j + 2], loss[j - 1 : j + 2], 2)
    return float(min(np.polyval(coef, x), loss.min()))


def physics_only(fx: EffectParams) -> EffectParams:
    """fx with its sensing effects off (the replay's cache key then ignores them)."""
    nominal = nominal_effects()
    return fx.replace(
        mount=nominal.mount,
        filter_on=nominal.filter_on,
        gyro_bias=nominal.gyro_bias,
        noise=nominal.noise,
        beta=nominal.beta,
        sensor_latency=nominal.sensor_latency,
        noise_key=nominal.noise_key,
    )


def _refine(grid: np.ndarray, loss: np.ndarray) -> float:
    """The vertex of the parabola through the best grid point and its neighbours (the three
    end points when the best is at an end), kept inside those three points."""
    if len(grid) < 3:
        return float(grid[int(np.argmin(loss))])
    j = int(np.clip(np.argmin(loss), 1, len(grid) - 2))
    x, y = grid[j - 1 : j + 2], loss[j - 1 : j + 2]
    a, b, _ = np.polyfit(x, y, 2)
    if a <= 0:
        return float(grid[int(np.argmin(loss))])
    return float(np.clip(-b / (2 * a), x[0], x[2]))


def _curvature(grid: np.ndarray, loss: np.ndarray) -> float:
    j = int(np.clip(np.argmin(loss), 1, len(grid) - 2))
    a = np.polyfit(grid[j - 1 : j + 2], loss[j - 1 : j + 2], 2)[0]
    return float(2 * a)


def _bootstrap_grid(grid: np.ndarray, per: np.ndarray, reps: int = BOOTSTRAP) -> list[float]:
    """Refits over train trials drawn with replacement; per is (G, n_train) losses."""
    rng = np.random.default_rng(0)
    n = per.shape[1]
    return [_refine(grid, per[:, rng.integers(0, n, n)].mean(axis=1)) for _ in range(reps)]


def split_trials(n: int) -> tuple[list[int], list[int]]:
    """Alternate trials (file-name order) into train and held-out halves."""
    if n < 2:
        raise InputError(
            f"--logs: the diagnosis needs at least 2 trials (train and held out), got {n}"
        )
    return list(range(0, n, 2)), list(range(1, n, 2))


def _fit_record(fit: Fit, gap_nominal: float) -> dict:
    s = np.asarray(fit.samples, float)
    return {
        "effect": fit.effect,
        "fitted": fit.fitted,
        "unit": SPECS[fit.effect].unit,
        "fitted_std": float(s.std()) if s.size else None,
        "fitted_interval_90": [float(np.percentile(s, 5)), float(np.percentile(s, 95))]
        if s.size
        else None,
        "gap_after_deg": fit.gap_after_deg,
        "gap_after_std": _bootstrap_mean_std(fit.per_trial_after),
        "shrink": 1.0 - fit.gap_after_deg / gap_nominal if gap_nominal > 0 else 0.0,
        "per_sensor_after_deg": [float(v) for v in fit.per_sensor_after],
        "train_loss_rad2": fit.train_loss,
        "method": fit.method,
    }


def _bootstrap_mean_std(values: np.ndarray, reps: int = BOOTSTRAP) -> float:
    v = np.asarray(values, float)
    if v.size < 2:
        return 0.0
    rng = np.random.default_rng(1)
    return float(np.std([v[rng.integers(0, v.size, v.size)].mean() for _ in range(reps)]))


def diagnose(
    trials: TrialSet,
    sim: Simulator | None = None,
    grad_steps: int = 0,
    candidates: tuple[str, ...] = NAMES,
    progress=None,
    max_combined: int = MAX_COMBINED,
) -> tuple[dict, dict]:
    """The whole diagnosis (module docstring).

    Returns:
      (report: the JSON-able report (`gap_nominal_deg`, `where`, `ranking`, `selected`, ...),
       extras: arrays for the figures: nominal and selected replays of the held-out trials).
    """
    t0 = time.time()
    progress = progress or (lambda msg: None)
    sim = sim or Simulator(trials)
    for c in candidates:
        if c not in SPECS:
            raise InputError(f"unknown effect {c!r}; known effects: {', '.join(NAMES)}")
    train, test = split_trials(trials.n)
    diag = Diagnosis(trials, sim, train, test, grad_steps, candidates, progress)
    nominal = nominal_effects()
    progress("nominal replay")
    res = diag.replay(nominal, list(range(trials.n)))
    nom_obs = diag.obs_of(nominal, list(range(trials.n)))
    contact = np.stack([r["contact"] for r in res])
    where = where_breakdown(trials, nom_obs, contact)
    per_trial_nom, per_sensor_nom = diag.score(nom_obs[test], test)
    gap_nominal = float(per_trial_nom.mean())
    fits = sorted(diag.fit_many(candidates, nominal), key=lambda f: f.gap_after_deg)
    # gradient steps on the best-ranked candidates the simulator can differentiate
    fits = [
        diag.refine_by_gradient(diag.refine_locally(f)) if i < REFINE_TOP else f
        for i, f in enumerate(fits)
    ]
    fits.sort(key=lambda f: f.gap_after_deg)
    ranking = [_fit_record(f, gap_nominal) for f in fits]
    # greedy combination, among the effects that explain some of the gap alone
    selected: list[Fit] = []
    current_gap, current = gap_nominal, nominal
    if fits and fits[0].gap_after_deg < (1 - MIN_GAIN) * gap_nominal:
        selected.append(fits[0])
        current_gap, current = fits[0].gap_after_deg, fits[0].params
        pool = [f.effect for f in fits[1:] if f.gap_after_deg < (1 - POOL_GAIN) * gap_nominal]
        while len(selected) < max_combined and pool:
            progress(f"combine {'+'.join(f.effect for f in selected)} with {', '.join(pool[:2])}")
            tries = diag.fit_many(pool[:2], current)
            best = min(tries, key=lambda f: f.gap_after_deg)
            best = diag.refine_by_gradient(diag.refine_locally(best))
            if best.gap_after_deg >= (1 - MIN_GAIN) * current_gap:
                break
            selected.append(best)
            current_gap, current = best.gap_after_deg, best.params
            pool = [p for p in pool if p != best.effect]
    sel_fits = []
    for f in selected:
        sel_fits.append(
            {
                "effect": f.effect,
                "fitted": scalar_of(current, f.effect),
                "unit": SPECS[f.effect].unit,
            }
        )
    sel_obs = diag.obs_of(current, test)
    sel_trial, sel_sensor = diag.score(sel_obs, test)
    report = {
        "gap_nominal_deg": gap_nominal,
        "gap_nominal_per_sensor_deg": [float(v) for v in per_sensor_nom],
        "gap_nominal_std": _bootstrap_mean_std(per_trial_nom),
        "where": where,
        "ranking": ranking,
        "selected": {
            "effects": sel_fits,
            "gap_deg": float(sel_trial.mean()),
            "shrink": 1.0 - float(sel_trial.mean()) / gap_nominal if gap_nominal > 0 else 0.0,
            "per_sensor_deg": [float(v) for v in sel_sensor],
            "verdict": _verdict(sel_fits, gap_nominal, float(sel_trial.mean())),
        },
        "split": {
            "train": [trials.names[i] for i in train],
            "test": [trials.names[i] for i in test],
        },
        "n_trials": trials.n,
        "sources": sorted(set(trials.sources)),
        "notes": trials.notes,
        "grad_steps": grad_steps,
        "max_combined": max_combined,
        "gradient_fits": diag.grad_traces,
        "simulated_trials": sim.runs,
        "seconds": time.time() - t0,
    }
    extras = {
        "test": test,
        "nominal_obs": nom_obs[test],
        "selected_obs": sel_obs,
        "real_obs": trials.obs[test],
        "mask": trials.mask[test],
    }
    return report, extras


def _verdict(sel: list[dict], nominal: float, after: float) -> str:
    if not sel:
        return (
            "no candidate effect cuts the held-out gap by 10 % or more: the gap is not explained "
            "by the modelled effects (or there is none)"
        )
    names = " + ".join(f"{s['effect']} = {s['fitted']:.3g} {s['unit']}" for s in sel)
    return f"{names} explains the gap: {nominal:.2f} deg -> {after:.2f} deg held out"
