"""`jaxiil gap adapt`: paired data against a planted gap, statistics, CLI errors."""

from __future__ import annotations

import argparse
import json

import jax
import numpy as np
import pytest

from jaxiil.agents.envs import make_env
from jaxiil.agents.networks import Networks
from jaxiil.errors import InputError
from jaxiil.reality import adapt_command
from jaxiil.reality.adapt_measure import wilson
from jaxiil.reality.adapt_pairs import collect_pairs

from ..agents.conftest import make_cfg
from .test_finetune import Delayed


def test_pairs_are_synchronized_under_the_same_actions():
    sim_env = make_env("memory", {"length": 4})
    real_env = Delayed(sim_env)  # reports -obs, one step late
    nets = Networks(2, 1, make_cfg().network)
    actor = nets.init_actor(jax.random.key(0))
    out = collect_pairs(real_env, sim_env, nets, actor, 6, 4, jax.random.key(1), batch=4)
    real, sim = out["real"], out["sim"]
    assert real.shape == sim.shape == (6, 5, 2) and out["actions"].shape == (6, 4, 1)
    assert out["dropped"] == 0 and out["policy"].sum() == 3
    # the planted truth: real_0 = -sim_0, real_k = -sim_{k-1}
    np.testing.assert_allclose(real[:, 0], -sim[:, 0])
    np.testing.assert_allclose(real[:, 1:], -sim[:, :-1])
    # the same reset key starts the same trial: the cue (shown at step 0) agrees
    assert set(np.unique(np.abs(sim[:, 0, 0]))) == {1.0}
    # the random driver's commands are smooth and in range; the policy's differ from them
    assert np.all(np.abs(out["actions"]) <= 1.0)
    # trials longer than the episode end early in both envs and are dropped
    long = collect_pairs(real_env, sim_env, nets, actor, 3, 6, jax.random.key(1), batch=4)
    assert long["dropped"] == 3 and len(long["real"]) == 0


def test_wilson_interval_known_values():
    lo, hi = wilson(0, 10)
    assert lo == 0.0 and hi == pytest.approx(0.2775, abs=1e-4)
    lo, hi = wilson(5, 10)
    assert lo == pytest.approx(0.2366, abs=1e-4) and hi == pytest.approx(0.7634, abs=1e-4)
    assert all(np.isnan(wilson(0, 0)))


def _parse(argv):
    parser = argparse.ArgumentParser()
    adapt_command.add_arguments(parser)
    return parser.parse_args(argv)


def test_cli_errors_name_what_is_wrong(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    (run / "config.json").write_text(json.dumps({}))
    out = tmp_path / "out"
    cases = [
        (["--run", str(tmp_path / "nope"), "--out", str(out)], "does not exist"),
        (["--run", str(tmp_path), "--out", str(out)], "no config.json"),
        (["--run", str(run), "--out", str(run)], "must differ"),
        (["--run", str(run), "--out", str(out), "--mapper-gru", "64,x"], "--mapper-gru"),
        (["--run", str(run), "--out", str(out), "--effects", "imu_wobble=3"], "imu_wobble"),
        (["--run", str(run), "--out", str(out), "--effects", "stiffness=99"], "stiffness"),
        (["--run", str(run), "--out", str(out), "--effects-file", "nope.yaml"], "nope.yaml"),
        (["--run", str(run), "--out", str(out), "--effect-run", str(tmp_path)], "--effect-run"),
    ]
    for argv, message in cases:
        with pytest.raises(InputError, match=message):
            adapt_command.run(_parse(argv))
    (out / "x").parent.mkdir()
    (out / "x").write_text("")
    with pytest.raises(InputError, match="not empty"):
        adapt_command.run(_parse(["--run", str(run), "--out", str(out)]))
    for bad in (
        ["--pairs", "0"],
        ["--eval-envs", "-1"],
        ["--anchor-weight", "-1"],
        ["--anchor-weight", "nan"],
        ["--anchor-phases", "contact"],
        ["--reality-dt", "0"],
        ["--reality-dt", "nan"],
        ["--reality-stall", "-5"],
        ["--effects", "a=1", "--effects-file", "f"],
    ):
        with pytest.raises(SystemExit):
            _parse(["--run", str(run), "--out", str(out), *bad])


def test_report_table_renders_every_row():
    m = {"success": 0.25, "success_lo": 0.1, "success_hi": 0.5, "encounter": 0.5,
         "coverage": 0.3, "return": 1.5, "episodes": 8.0}  # fmt: skip
    errs = {"geodesic_deg": 9.0, "geodesic_deg_per_sensor": [9.0] * 4, "mse": 0.01}
    report = {
        "run": "r", "stage": "iil", "step": 3, "effects": {"described": "x=1", "seed": 0},
        "eval": {"episodes_per_condition": 8}, "pairs": {"dropped": 0},
        "conditions": [
            {"policy": "a", "env": "e", "observations": "raw IMU", "metrics": m},
            {"policy": "b", "env": "e", "observations": "raw IMU", "metrics": None, "note": "n"},
        ],
        "mapper": {"trials": {"train": 3, "heldout": 1}, "steps_per_trial": 5, "heldout": errs,
                   "heldout_unmapped": {**errs, "geodesic_deg": 20.0}},
        "command": "jaxiil gap adapt", "device": "cpu", "wall_s": 1.0, "timings_s": {"a": 1.0},
        "reused": ["pairs"],
    }  # fmt: skip
    text = adapt_command._markdown(report)
    assert "integrated at dt = nan s, servo stall tension n/a" in text  # an older report
    report.update(reality_dt=5e-5, reality_stall_tension=130.0)
    text = adapt_command._markdown(report)
    assert "integrated at dt = 5e-05 s, servo stall tension 130 N." in text
    # the reality model's own step and servo limit are section overrides of the run's env
    base = {"name": "blind_grasp", "config": "a.yaml", "task": {"task_time": 8.0}}
    real = adapt_command._real_arm_section(base, 5e-5, 130.0)
    assert real["task"] == {"task_time": 8.0, "dt": 5e-5}
    assert real["tendons"] == {"stall_tension": 130.0} and base["task"] == {"task_time": 8.0}
    assert adapt_command._real_arm_section(base, None, None) == base
    assert "| a | e | raw IMU | 25.0 % | 10.0 % – 50.0 % | 50.0 % | 0.300 | 1.50 | 8 |" in text
    assert "not measured: n" in text and "91.4 %" in text and "71.1 %" in text
    assert "| raw reality-model observations | 20.00 |" in text
    assert "reused from an earlier invocation (not timed here): pairs." in text
    assert "Fine-tuning: n/a iterations, no anchor." in text  # a report from before anchors
    report["finetune"] = {"iterations": 30, "anchor_weight": 2.0, "anchor_phases": "grasp"}
    assert (
        "30 iterations, anchored to the simulation policy's actions (weight 2, after the "
        "first contact)" in adapt_command._markdown(report)
    )


def test_module_entry_point_exits_2_with_one_line(tmp_path, capsys):
    code = adapt_command.main(["--run", str(tmp_path / "nope"), "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err.strip()
    assert code == 2 and "\n" not in err and "does not exist" in err


def test_shipped_adapt_configs_validate_and_use_the_real_arm_effects():
    from pathlib import Path

    from jaxiil.agents.config import load_config
    from jaxiil.reality.adapt_env import effect_set

    root = Path(__file__).resolve().parents[2] / "experiments" / "configs"
    paths = sorted(root.glob("adapt*.yaml"))
    assert paths
    for path in paths:
        cfg = load_config(path)
        assert cfg.env.name == "reality" and cfg.env.kwargs["base"]["name"] == "blind_grasp"
        fx = effect_set(cfg.env.kwargs["effects"], cfg.env.kwargs["seed"])
        assert fx == effect_set(adapt_command.REAL_ARM_EFFECTS, 0)


def test_gap_adapt_through_the_jaxiil_command(tmp_path, capsys):
    from jaxiil.cli import main

    assert main(["gap", "adapt", "--run", str(tmp_path / "nope"), "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "does not exist" in err


def test_diagnosed_effects_come_from_the_report_selection(tmp_path):
    report = {
        "gap_nominal_deg": 9.0,
        "selected": {
            "effects": [
                {"effect": "stiffness", "fitted": 0.3054, "unit": "relative"},
                {"effect": "imu_misalignment", "fitted": 4.5, "unit": "deg"},
            ],
            "gap_deg": 0.2,
        },
    }
    path = tmp_path / "report.json"
    path.write_text(json.dumps(report))
    text = adapt_command.diagnosed_effects(path)
    assert text == "stiffness=0.3054,imu_misalignment=4.5"
    from jaxiil.reality.effects import parse_effects

    assert parse_effects(text).magnitudes["stiffness"] == pytest.approx(0.3054)
    # what is wrong is named: no file, no selection, an empty one, an unknown or wild effect
    cases = [
        (tmp_path / "none.json", None, "does not exist"),
        (tmp_path / "bad.json", "{not json", "not a JSON report"),
        (tmp_path / "nosel.json", json.dumps({"ranking": []}), "selected.effects"),
        (tmp_path / "empty.json", json.dumps({"selected": {"effects": []}}), "selected no effect"),
        (
            tmp_path / "wobble.json",
            json.dumps({"selected": {"effects": [{"effect": "imu_wobble", "fitted": 1.0}]}}),
            "imu_wobble",
        ),
        (
            tmp_path / "wild.json",
            json.dumps({"selected": {"effects": [{"effect": "stiffness", "fitted": 99.0}]}}),
            "stiffness",
        ),
    ]
    for p, body, message in cases:
        if body is not None:
            p.write_text(body)
        with pytest.raises(InputError, match=message):
            adapt_command.diagnosed_effects(p)
    run = tmp_path / "run"
    run.mkdir()
    (run / "config.json").write_text(json.dumps({}))
    argv = ["--run", str(run), "--out", str(tmp_path / "o"), "--diagnosis", str(p)]
    with pytest.raises(InputError, match="--diagnosis"):
        adapt_command.run(_parse(argv))
