"""Learning checks: each trains a tiny network for real and can fail.

Figures (eval over 256 memory episodes / 128 point-mass episodes, deterministic policy):
recurrent SAC solves the memory task, a feedforward one stays at chance; SAC drives the point
mass to its goal; the temperature moves so the entropy approaches its target from either side.
"""

from __future__ import annotations

import csv
import math

import jax
import numpy as np
import pytest

from jaxiil.agents import program
from jaxiil.agents.envs import make_env
from jaxiil.agents.train import compiled

from .conftest import make_cfg

pytestmark = pytest.mark.slow

MEMORY_LOOP = {"exploration_iters": 120, "eval_envs": 256, "eval_steps": 4}


def _rows(path):
    with open(path, newline="") as f:
        return [{k: float(v) if v else math.nan for k, v in r.items()} for r in csv.DictReader(f)]


def test_recurrent_sac_solves_the_memory_task(tmp_path):
    res = program.train(make_cfg(loop=MEMORY_LOOP), tmp_path, ("exploration",))
    ev = res["exploration"]["final_eval"]
    print("memory, recurrent:", ev)
    assert ev["episodes"] == 256
    assert ev["success"] >= 0.9


def test_feedforward_sac_stays_at_chance_on_the_memory_task(tmp_path):
    # no previous-action input either: a feedforward policy could pass the cue on through it
    cfg = make_cfg(
        network={"gru_sizes": [], "critic_gru_sizes": [], "prev_action": False}, loop=MEMORY_LOOP
    )
    ev = program.train(cfg, tmp_path, ("exploration",))["exploration"]["final_eval"]
    print("memory, feedforward:", ev)
    # chance is 0.5: 256 episodes give a standard deviation of about 0.03
    assert 0.35 <= ev["success"] <= 0.65
    assert abs(ev["return"]) < 0.25


@pytest.fixture(scope="module")
def point_mass_run(tmp_path_factory):
    """SAC on the point mass's grasp reward: the iil stage with an exploration share of 0 (every
    transition to the SAC objective), a random actor standing in for the unused reference."""
    cfg = make_cfg(
        env={"name": "point_mass", "max_steps": 20},
        iil={"start": 0.0, "floor": 0.0},
        sac={"gamma": 0.95, "init_alpha": 1.0, "batch_size": 32},
        loop={
            "iil_iters": 150,
            "num_envs": 16,
            "updates_per_iter": 8,
            "eval_envs": 128,
            "eval_steps": 20,
            "eval_every": 75,
        },
    )
    env = make_env(cfg.env.name, cfg.env.kwargs)
    ctx, _ = compiled(cfg, env, "iil")
    reference = ctx.nets.init_actor(jax.random.key(5))
    out = tmp_path_factory.mktemp("point_mass")
    res = program.run_stage(cfg, env, "iil", out, False, reference, progress=False)
    return res, _rows(out / "metrics.csv"), -1.0 * env.action_size


def test_sac_solves_the_point_mass(point_mass_run):
    res, rows, _ = point_mass_run
    first_eval = next(r for r in rows if not math.isnan(r["eval_success"]))
    print("point mass: first eval", first_eval["eval_success"], "final", res["final_eval"])
    assert res["final_eval"]["success"] >= 0.8
    assert res["final_eval"]["return"] > first_eval["eval_return"] + 3.0


def test_temperature_decreases_while_entropy_is_above_target(point_mass_run):
    _, rows, target = point_mass_run
    trained = [r for r in rows if not math.isnan(r["alpha"])]
    alpha = np.array([r["alpha"] for r in trained])
    entropy = np.array([r["entropy"] for r in trained])
    assert np.all(entropy[5:] > target)  # the regime of this check
    assert alpha[-1] < 0.5 * alpha[0]
    assert np.all(np.diff(alpha[5:]) < 0)
    assert entropy[-1] < entropy.max() - 0.2  # and the entropy comes down towards the target


def test_temperature_rises_when_target_entropy_is_unreachable(tmp_path):
    # target +1 nat per action dimension: above the squashed Gaussian's maximum (log 2)
    cfg = make_cfg(
        sac={"target_entropy_scale": -1.0, "init_alpha": 0.05, "alpha_lr": 0.01},
        loop={"exploration_iters": 30},
    )
    program.train(cfg, tmp_path, ("exploration",))
    rows = [r for r in _rows(tmp_path / "exploration/metrics.csv") if not math.isnan(r["alpha"])]
    alpha = np.array([r["alpha"] for r in rows])
    assert alpha[-1] > 1.5 * alpha[0]
    assert np.all(np.diff(alpha) > 0)
