"""The gradient of the diagnosis's loss through the reality model: finite and right.

For every effect, d(train loss)/d(magnitude) by `jax.grad` (`gradfit.scalar_gradient`) is
finite and agrees with a central finite difference of the same loss, at a point away from the
truth, in float64; and the gradient fit lowers both the fit error and the held-out loss of a
planted stiffness relative to the diagnosis's sweep (coarse grid, parabola, local sweep).

All of it runs in one subprocess with jax_enable_x64 (it would change the dtype of every other
test's arrays in this process), sharing one compilation of value_and_grad (minutes on two CPU
cores: marked slow).

Tolerance of the comparison: 2 % of the finite difference (40 % for the tendon slack, see RTOL).
With float64 arithmetic the central difference's own truncation error at a step of 1e-2 of
the magnitude's scale is ~1e-4 relative, but the env hands its IMU streams over in float32
(its observation contract), so the loss carries ~1e-7 relative rounding noise, which is what
sets the step (at 1e-3 the smallest gradients, damping's and the IMU mass's, were 6 % and 2 %
off); the models are also piecewise smooth (clip, floor of a latency, contact, a tendon
getting taut), so a step may straddle a kink. A wrong chain rule (a dropped term, a doubled
one, a NaN, a derivative halved by a tie in `clip`) is off by far more: each of those was
found by this check, at factors 2 and 0.5.
"""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]

# (effect, magnitude at which the gradient is checked, CLI units), away from the truth below
POINTS = {
    "stiffness": 0.1,
    "damping": 0.2,
    "imu_mass": 2.0,
    "precurvature": 0.5,
    "tendon_friction": 0.1,
    "tendon_slack": 1.0,
    "base_lag": 0.15,
    "actuator_latency": 30.0,
    "imu_misalignment": 1.5,
    "sensor_latency": 20.0,
    "imu_filter": 0.5,
}
TRUTH = (
    "stiffness=0.3,damping=0.5,imu_mass=4,precurvature=0.8,tendon_friction=0.2,tendon_slack=2,"
    "base_lag=0.3,actuator_latency=60,imu_misalignment=3,sensor_latency=40,imu_filter=1"
)
# at zero magnitude the nominal value is selected (effect_params.at_magnitude): the derivative
# must still be the effect's (central difference where negative values exist, else forward)
AT_ZERO = {"stiffness": "central", "base_lag": "forward", "actuator_latency": "forward"}
# tendon slack: the tension k max(l - l0 + spool, 0) turns on at the substep the tendon gets
# taut, so the loss is piecewise linear in the slack with a kink every 10 um (the servo's travel
# in a substep), as wide as the difference's step: the difference averages neighbouring pieces
# (measured: 0.80 of the difference at a 1 um step, 0.65 at 10 um; the sign always right)
RTOL = {"tendon_slack": 0.4}
# the stiffness's loss curves the most: its difference's truncation error is 2 % at a step of
# 1e-2 (0.02 % at 1e-3, where its gradient is large enough for the float32 noise)
STEP = {"stiffness": 1e-3, "tendon_slack": 1e-3}
PLANTED_STIFFNESS = 0.3
GRAD_STEPS = 6


def _run_checks(out_path: str) -> None:
    """The subprocess: every gradient, its finite difference, and the planted fit (JSON)."""
    import jax

    jax.config.update("jax_enable_x64", True)
    import jax.numpy as jnp
    import numpy as np

    from jaxiil.arm.env import BlindGraspEnv
    from jaxiil.reality import diagnose, gradfit, model, trials
    from jaxiil.reality import effect_params as ep
    from jaxiil.reality.effects import parse_effects

    task = {"control_hz": 10.0, "samples_per_step": 4, "settle_time": 0.1}
    cfg = trials.trial_config({"task": task}, seconds=0.5)  # 5 control steps, 4 logged
    env = model.nominal_env(BlindGraspEnv(cfg))
    # rest, then tendon pulls a servo reaches within a step (its speed is 5 mm a step here,
    # so a latency shows), reversals, base moves
    trial_a = [[-1, -1, 0, 0], [-0.85, -1, 0.8, 0], [-0.7, -0.9, -0.5, 0.6], [-0.8, -0.75, 0, -0.8]]
    trial_b = [[-1, -1, 0, 0], [-1, -0.85, -0.6, 0.4], [-0.9, -0.7, 0.7, 0], [-0.75, -0.8, 0, 0.9]]
    mask = np.ones((1, 4))

    def batch(acts, real):
        return gradfit.make_batch(np.asarray([acts], np.float32), [[0.1, 0.05]], [0.3], real, mask)

    vg = gradfit.loss_and_grad(env)
    dummy = np.broadcast_to(np.eye(3), (1, 4, 4, 3, 3))

    def logs(fx, acts):
        (_, sim), _ = vg(fx, batch(acts, dummy))
        return np.asarray(sim)

    def loss(fx, b):
        (value, _), _ = vg(fx, b)
        return float(value)

    nominal = ep.nominal_effects()
    truth = ep.resolve(parse_effects(TRUTH, seed=1))
    real = batch(trial_a, logs(truth, trial_a))
    # directions for the effects whose scalar scales a direction (from the truth's draws)
    bases = {
        "precurvature": nominal.replace(precurvature=truth.precurvature),
        "imu_filter": nominal.replace(filter_on=truth.filter_on, gyro_bias=truth.gyro_bias),
        "imu_misalignment": nominal.replace(mount=truth.mount),
    }
    results = {"points": {}, "zero": {}}
    for name, v0 in POINTS.items():
        base = bases.get(name, nominal)
        value, grad = gradfit.scalar_gradient(env, base, name, v0, real)
        h = STEP.get(name, 1e-2) * max(abs(v0), 1.0)
        # with_scalar rounds the magnitude to float32: divide by the rounded step
        vp, vm = float(np.float32(v0 + h)), float(np.float32(v0 - h))
        lp = loss(ep.with_scalar(base, name, vp), real)
        lm = loss(ep.with_scalar(base, name, vm), real)
        results["points"][name] = {"grad": grad, "fd": (lp - lm) / (vp - vm), "loss": value}
    for name, kind in AT_ZERO.items():
        _, grad = gradfit.scalar_gradient(env, nominal, name, 0.0, real)
        h = 1e-3 * max(POINTS[name], 1.0)
        l0 = loss(ep.with_scalar(nominal, name, 0.0), real)
        lp = loss(ep.with_scalar(nominal, name, h), real)
        if kind == "central":
            lm = loss(ep.with_scalar(nominal, name, -h), real)
            fd = (lp - lm) / (2 * h)
        else:
            fd = (lp - l0) / h
        results["zero"][name] = {"grad": grad, "fd": fd, "kind": kind}

    # the planted fit: the diagnosis's sweep, then its gradient fit
    planted = ep.with_scalar(nominal, "stiffness", PLANTED_STIFFNESS)
    train = batch(trial_a, logs(planted, trial_a))
    held_out = batch(trial_b, logs(planted, trial_b))
    grid = np.array(sorted({0.0, *diagnose.GRIDS["stiffness"]}))
    coarse = np.array([loss(ep.with_scalar(nominal, "stiffness", v), train) for v in grid])
    v = float(diagnose._refine(grid, coarse))
    span = float(grid[-1] - grid[0])
    local = np.array([v - span / 12, v, v + span / 12])
    fine = np.array([loss(ep.with_scalar(nominal, "stiffness", p), train) for p in local])
    vertex = float(diagnose._refine(local, fine))
    candidates = [(loss(ep.with_scalar(nominal, "stiffness", vertex), train), vertex)]
    candidates += list(zip(fine.tolist(), local.tolist(), strict=True))
    sweep_loss, sweep_value = min(candidates)
    bounds = diagnose.trust_interval("stiffness", sweep_value, span)
    curvature = float(diagnose._curvature(local, fine))  # as the diagnosis passes it
    fit = gradfit.fit_magnitude(
        env, nominal, "stiffness", sweep_value, bounds, train, GRAD_STEPS, curvature=curvature
    )
    results["fit"] = {
        "sweep_value": sweep_value,
        "sweep_train_loss": sweep_loss,
        "grad_value": fit.value,
        "grad_train_loss": fit.loss,
        "values": fit.values,
        "losses": fit.losses,
        "sweep_held_out": loss(ep.with_scalar(nominal, "stiffness", sweep_value), held_out),
        "grad_held_out": loss(ep.with_scalar(nominal, "stiffness", fit.value), held_out),
        "dtype": str(jnp.asarray(0.0).dtype),
    }
    Path(out_path).write_text(json.dumps(results, indent=1))


def _checks(tmp_dir: Path) -> dict:
    out = tmp_dir / "checks.json"
    env = dict(os.environ, JAX_ENABLE_X64="1", PYTHONPATH=str(ROOT))
    proc = subprocess.run(
        [sys.executable, __file__, str(out)],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=1800,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(out.read_text())


@pytest.mark.slow
def test_gradients_through_the_reality_model(tmp_path):
    """One test (one subprocess, one compilation): under pytest-xdist a module fixture would run
    once per worker that draws one of several tests."""
    checks = _checks(tmp_path)
    assert checks["fit"]["dtype"] == "float64"
    _every_effect_matches_a_central_difference(checks)
    _the_gradient_at_zero_magnitude_is_the_effects(checks)
    _gradient_steps_improve_on_the_sweep(checks)


def _every_effect_matches_a_central_difference(checks):
    points = checks["points"]
    assert set(points) == set(POINTS)
    for name, r in points.items():
        assert r["grad"] == r["grad"] and abs(r["grad"]) < float("inf"), (name, r)
        assert r["fd"] != 0.0, (name, r)  # every effect moves this loss: not a vacuous check
        rel = RTOL.get(name, 0.02)
        assert r["grad"] == pytest.approx(r["fd"], rel=rel), (name, r)


def _the_gradient_at_zero_magnitude_is_the_effects(checks):
    for name, r in checks["zero"].items():
        assert r["fd"] != 0.0, (name, r)
        # a forward difference is first-order accurate: 5 %
        rel = 0.02 if r["kind"] == "central" else 0.05
        assert r["grad"] == pytest.approx(r["fd"], rel=rel), (name, r)


def _gradient_steps_improve_on_the_sweep(checks):
    """On a planted stiffness: the fit error halved, the train and held-out losses lower."""
    fit = checks["fit"]
    sweep_err = abs(fit["sweep_value"] - PLANTED_STIFFNESS)
    grad_err = abs(fit["grad_value"] - PLANTED_STIFFNESS)
    assert grad_err < 0.5 * sweep_err, fit
    assert fit["grad_train_loss"] < fit["sweep_train_loss"], fit
    assert fit["grad_held_out"] < fit["sweep_held_out"], fit


def test_the_fit_finds_a_quadratics_minimum_and_stays_inside_its_bounds(monkeypatch):
    """fit_magnitude's steps alone, on a known loss (no simulation): c (v - m)^2."""
    from jaxiil.reality import gradfit

    def run(minimum, curvature_error, steps=8):
        c = 3.0e-3

        def fake(env, base, name, value, batch):
            return c * (value - minimum) ** 2, 2.0 * c * (value - minimum)

        monkeypatch.setattr(gradfit, "scalar_gradient", fake)
        # the sweep's curvature is only an estimate: off by a factor
        return gradfit.fit_magnitude(
            None, None, "stiffness", 0.29, (0.1, 0.5), None, steps, 2.0 * c * curvature_error
        )

    for error in (0.5, 1.0, 3.0):
        fit = run(0.3137, error)
        assert abs(fit.value - 0.3137) < 2e-3, (error, fit.values)
    edge = run(0.8, 1.0)  # beyond the trust interval: it goes to the edge, never past it
    assert all(0.1 <= v <= 0.5 for v in edge.values) and edge.value == 0.5
    flat = run(0.3137, -1.0)  # a sweep that was not convex: a fixed first step, still there
    assert abs(flat.value - 0.3137) < 5e-3, flat.values
    # an effect the sweep found absent starts at its range's end, 0 (the sigmoid it replaced
    # jumped from end to end there)
    monkeypatch.setattr(gradfit, "scalar_gradient", lambda e, b, n, v, t: (v**2, 2.0 * v))
    absent = gradfit.fit_magnitude(None, None, "imu_mass", 0.0, (0.0, 1.5), None, 4, 2.0)
    assert absent.values == [0.0] and absent.value == 0.0  # zero gradient there: it stops
    monkeypatch.setattr(
        gradfit, "scalar_gradient", lambda e, b, n, v, t: ((v - 0.2) ** 2, 2 * (v - 0.2))
    )
    near = gradfit.fit_magnitude(None, None, "imu_mass", 0.0, (0.0, 1.5), None, 6, 2.0)
    assert all(0.0 <= v <= 1.5 for v in near.values) and abs(near.value - 0.2) < 1e-6


if __name__ == "__main__":
    _run_checks(sys.argv[1])
