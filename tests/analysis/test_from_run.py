"""`--run DIR`: rolling a trained run out on the arm into records, and the reports from them.

One tiny run (n_elem 10, dt 2e-4, 10 Hz control, an 8-step episode, GRU 8, three iterations of
the exploration stage) is trained once for the module; everything else rolls it out.
"""

from __future__ import annotations

import json
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxiil import cli
from jaxiil.agents.config import config_from_dict
from jaxiil.analysis import rollout as ro
from jaxiil.errors import InputError

TASK = {
    "dt": 2.0e-4,
    "control_hz": 10.0,
    "task_time": 0.5,
    "lift_time": 0.2,
    "hold_time": 0.1,
    "samples_per_step": 1,
    "settle_time": 0.5,
}
ENV = {"name": "blind_grasp", "arm": {"n_elem": 10}, "task": TASK}
TINY_RUN = {
    "env": ENV,
    "network": {
        "gru_sizes": [8],
        "mlp_hidden": [8],
        "critic_gru_sizes": [8],
        "critic_mlp_hidden": [8],
    },
    "replay": {"capacity": 64, "burn_in": 2},
    "sac": {"batch_size": 4},
    "loop": {
        "num_envs": 4,
        "steps_per_iter": 4,
        "updates_per_iter": 1,
        "warmup_iters": 2,
        "exploration_iters": 3,
        "iil_iters": 3,
        "eval_every": 0,
        "eval_envs": 4,
        "eval_steps": 8,
        "checkpoint_every": 2,
        "keep_checkpoints": 3,
        "progress": False,
    },
}


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    from jaxiil.agents.train import train

    run_dir = tmp_path_factory.mktemp("tiny_run")
    train(config_from_dict(TINY_RUN), run_dir, ("exploration",), progress=False)
    return run_dir


CHUNK = 4  # one batch shape for every rollout here: the module compiles one rollout program


def _still_actor(params):
    """The run's actor with every weight zeroed and the mean's bias at (-20, -20, 0, 0): it
    releases both tendons (tanh(-20) = -1 in float32) and commands the base to stay."""
    still = jax.tree.map(jnp.zeros_like, params)
    still["params"]["mean"]["bias"] = jnp.array([-20.0, -20.0, 0.0, 0.0])
    return still


def test_still_arm_touches_nothing_and_objects_sit_in_their_cells(tiny_run):
    stage = ro.load_stage(tiny_run, "exploration")
    env = stage.env()
    region = (-0.15, 0.15, -0.15, 0.15)
    pl = ro.grid_placements(region, (3, 3), 2, (0.035, 0.035), (0.1, 0.1))
    k = env.config.task.episode_steps
    still = _still_actor(stage.params(stage.steps[-1]))
    out = ro.rollout(env, stage.policy(env), still, pl, chunk=CHUNK)
    np.testing.assert_array_equal(
        out["actions"], np.broadcast_to([-1.0, -1.0, 0.0, 0.0], out["actions"].shape)
    )
    meta = {
        "policy": "still",
        "object": "cylinder",
        "checkpoint_step": None,
        "control_hz": 10.0,
        "workspace": list(region),
        "grid": [3, 3],
    }
    rec = ro.to_records(out, pl, meta)
    cells = np.asarray(rec.meta["cells"])
    kept = np.asarray(out["placed"])
    lo, hi = np.asarray(pl.region_lo)[kept], np.asarray(pl.region_hi)[kept]
    # every kept object lies in its own cell and clear of the hanging arm (r + arm r + 1 cm)
    assert np.all((rec.object_xy >= lo - 1e-6) & (rec.object_xy <= hi + 1e-6))
    assert np.all(np.linalg.norm(rec.object_xy, axis=1) >= 0.035 + 0.012 + 0.01 - 1e-6)
    # the centre cell ([-0.05, 0.05]^2) is mostly within 5.7 cm of the arm: some get dropped,
    # the outer cells never
    assert rec.n_episodes + rec.meta["n_dropped_unplaceable"] == 18
    assert set(range(9)) - {4} <= set(cells.tolist())
    # a still arm never reaches an object placed clear of it: no encounter, whole episodes
    assert not rec.encountered.any() and not rec.success.any()
    assert rec.valid.all() and rec.valid.shape[1] == k
    assert np.abs(rec.tip_xy).max() < 0.01
    assert np.allclose(rec.base_xy, 0.0, atol=1e-6)


def test_recorded_actions_and_latents_are_the_actor_on_the_recorded_observations(tiny_run):
    from jaxiil.agents.networks import unroll

    stage = ro.load_stage(tiny_run, "exploration")
    env = stage.env()
    step = stage.steps[-1]
    params = stage.params(step)
    policy = stage.policy(env)
    pl = ro.grid_placements((-0.15, 0.15, -0.15, 0.15), (2, 1), 2, (0.035, 0.035), (0.1, 0.1))
    out = ro.rollout(env, policy, params, pl, chunk=CHUNK)
    # independent path: the actor unrolled over the recorded observations, time-major
    obs = jnp.asarray(np.swapaxes(out["obs"], 0, 1))
    resets = jnp.zeros(obs.shape[:2], bool).at[0].set(True)
    carry = policy.nets.zero_state((obs.shape[1],)).actor
    _, carries, (mean, _) = unroll(
        lambda c, x: policy.nets.actor_step(params, c, x), carry, obs, resets
    )
    np.testing.assert_allclose(np.swapaxes(np.tanh(mean), 0, 1), out["actions"], atol=1e-5)
    np.testing.assert_allclose(np.swapaxes(carries[0], 0, 1), out["latents"], atol=1e-5)
    # the policy moved the arm: the recorded observation changes after step 0
    assert np.abs(out["obs"][:, -1] - out["obs"][:, 0]).max() > 1e-4


def test_eval_and_analyze_run_end_to_end(tiny_run, tmp_path, capsys):
    out = tmp_path / "results"
    common = [
        "--run",
        str(tiny_run),
        "--stage",
        "exploration",
        "--grid",
        "2",
        "2",
        "--seeds",
        "2",
        "--checkpoints",
        "all",
        "--chunk",
        str(CHUNK),
        "--out",
        str(out),
    ]
    # the same run again as a --compare run: same policy, same placements, so the same coverage
    compare = ["--compare", f"RNN={tiny_run}", "--compare-checkpoints", "last", "--no-raster"]
    code = cli.main(["eval", *common, "--objects", "--sizes", "0.03", "--masses", *compare])
    assert code == 0, capsys.readouterr().err
    metrics = json.loads((out / "metrics.json").read_text())
    cov = metrics["eval"]["coverage"]
    assert set(cov) == {"IIP", "RNN"} and cov["IIP"] == cov["RNN"]
    over = metrics["eval"]["coverage_over_training"]
    assert [r["step"] for r in over["RNN"]] == [3] and len(over["IIP"]) == 2
    conds = metrics["eval"]["conditions"]
    assert set(conds) == {"IIP / cylinder", "IIP / cylinder r=0.03 m"}
    n_main = conds["IIP / cylinder"]["n_episodes"]
    assert 0 < n_main <= 8  # 2 x 2 cells x 2 seeds, minus unplaceable ones
    assert conds["IIP / cylinder r=0.03 m"]["meta"]["object_radius"] == pytest.approx(0.03)
    assert (out / "success_maps.png").is_file() and (out / "report.md").is_file()
    saved = sorted(p.name for p in (out / "records").iterdir())
    # two conditions and the two kept checkpoints; the compare run's main set and last checkpoint
    assert len(saved) == 2 + 2 + 2
    before = {p.name: p.stat().st_mtime_ns for p in (out / "records").iterdir()}
    capsys.readouterr()
    code = cli.main(["analyze", *common])
    log = capsys.readouterr().out
    assert code == 0
    # analyze needs the same main and checkpoint sets: reused, not rolled out again
    assert "rolling out" not in log and log.count("reusing") == 3
    assert before == {p.name: p.stat().st_mtime_ns for p in (out / "records").iterdir()}
    metrics = json.loads((out / "metrics.json").read_text())
    assert {"eval", "analyze"} <= set(metrics)
    assert [r["step"] for r in metrics["analyze"]["checkpoints"]] == list(
        ro.load_stage(tiny_run, "exploration").steps
    )
    report = (out / "report.md").read_text()
    assert "IIP / cylinder" in report


def test_bad_run_options_are_one_line_errors(tiny_run, tmp_path, capsys):
    cases = [
        (["eval", "--run", str(tmp_path / "absent")], "no such folder"),
        (["eval", "--run", str(tmp_path)], "no config.json"),
        (["eval", "--run", str(tiny_run), "--objects", "teapot"], "teapot"),
        (["analyze", "--run", str(tiny_run), "--seeds", "0"], "--seeds"),
        (
            ["analyze", "--run", str(tiny_run), "--stage", "exploration", "--checkpoints", "7"],
            "no checkpoint",
        ),
        (["analyze", "--run", str(tiny_run)], "stage 'iil' has no checkpoint"),
    ]
    for argv, needle in cases:
        assert cli.main(argv) == 2, argv
        err = capsys.readouterr().err.strip()
        assert needle in err and "\n" not in err, (argv, err)


def test_step_selection_and_policy_names():
    assert ro.select_steps([50, 25, 75], "all") == [25, 50, 75]
    assert ro.select_steps([50, 25, 75], "last") == [75]
    assert ro.select_steps([50, 25, 75], "75,25") == [25, 75]
    with pytest.raises(InputError, match="no checkpoint"):
        ro.select_steps([25], "30")
    names = {}
    for name in ("cpu_iil", "cpu_rsac", "cpu_mlp_sac"):
        from jaxiil.agents.config import load_config

        names[name] = ro.policy_name(load_config(f"experiments/configs/{name}.yaml"))
    assert names == {"cpu_iil": "IIP", "cpu_rsac": "RNN", "cpu_mlp_sac": "MLP"}


def test_grid_placements_are_paired_and_cover_each_cell():
    pl = ro.grid_placements((-0.1, 0.1, 0.0, 0.2), (2, 4), 3, (0.03, 0.04), (0.1, 0.1), seed=5)
    assert pl.n == 24
    lo, hi = np.asarray(pl.region_lo), np.asarray(pl.region_hi)
    np.testing.assert_allclose(hi - lo, np.broadcast_to([0.1, 0.05], (24, 2)), atol=1e-7)
    # the cells tile the region exactly once (each appears `seeds` times)
    assert len({tuple(np.round(r, 6)) for r in lo}) == 8
    np.testing.assert_allclose(lo.min(0), [-0.1, 0.0], atol=1e-7)
    np.testing.assert_allclose(hi.max(0), [0.1, 0.2], atol=1e-7)
    again = ro.grid_placements((-0.1, 0.1, 0.0, 0.2), (2, 4), 3, (0.03, 0.04), (0.1, 0.1), seed=5)
    assert np.array_equal(jax.random.key_data(pl.key), jax.random.key_data(again.key))
    assert math.isclose(float(pl.radius[0, 1]), 0.04, rel_tol=1e-6)


def _grid_script():
    """experiments/scripts/grid_checkpoints.py, imported as a module."""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[2] / "experiments" / "scripts" / "grid_checkpoints.py"
    module_spec = importlib.util.spec_from_file_location("grid_checkpoints", path)
    script = importlib.util.module_from_spec(module_spec)
    module_spec.loader.exec_module(script)
    return script


def test_grid_over_checkpoints_pools_the_eval_grid(tiny_run, tmp_path, capsys):
    """experiments/scripts/grid_checkpoints.py rolls out the placements `jaxiil eval` uses: its
    newest checkpoint's counts are the eval report's, its sets sit in the same record cache,
    and the pooled figure sums the checkpoints."""
    from jaxiil.analysis.from_run import RolloutSpec

    script = _grid_script()
    out = tmp_path / "results"
    spec = RolloutSpec(grid=(2, 2), seeds=2, chunk=CHUNK)
    result = script.over_checkpoints(tiny_run, 2, spec, out, "exploration", average=2, each=True)
    steps = list(ro.load_stage(tiny_run, "exploration").steps)
    assert list(result["checkpoints"]) == [str(s) for s in steps[-2:]]
    assert result["average"]["steps"] == steps[-2:]
    # --each: the mean of two at each checkpoint with two kept ending at it; only the newest
    # of this run's two has one before it, and its mean is the --average row's actor
    averaged = result["averaged"]
    assert averaged["k"] == 2 and list(averaged["checkpoints"]) == [str(steps[-1])]
    assert averaged["checkpoints"][str(steps[-1])] == {
        k: v for k, v in result["average"].items() if k != "steps"
    }
    # --every M keeps the steps that are multiples of M (the cached sets are reused)
    thinned = script.over_checkpoints(tiny_run, 2, spec, out, "exploration", every=steps[-1])
    assert thinned["checkpoints"] == {str(steps[-1]): result["checkpoints"][str(steps[-1])]}
    with pytest.raises(InputError, match="is a multiple of 1000"):
        script.over_checkpoints(tiny_run, 2, spec, out, "exploration", every=1000)
    assert 0 <= result["average"]["success"] <= result["average"]["episodes"] == 8
    rows = result["checkpoints"].values()
    pooled = result["pooled"]
    assert pooled["episodes"] == sum(r["episodes"] for r in rows)
    assert pooled["success"] == sum(r["success"] for r in rows)
    assert pooled["ci95"][0] <= pooled["rate"] <= pooled["ci95"][1]
    for r in rows:
        assert 0 <= r["wrap"] <= r["encounter"] <= r["episodes"]
    capsys.readouterr()
    code = cli.main(
        ["eval", "--run", str(tiny_run), "--stage", "exploration", "--grid", "2", "2",
         "--seeds", "2", "--checkpoints", "last", "--chunk", str(CHUNK), "--objects",
         "--sizes", "--masses", "--no-raster", "--out", str(out)]
    )  # fmt: skip
    assert code == 0
    log = capsys.readouterr().out
    # the newest checkpoint's grid set was reused (eval rolls out only its over-training set)
    reused = [line for line in log.splitlines() if "reusing" in line]
    assert any(line.endswith(f"_step{steps[-1]}_g2x2_s2.npz") for line in reused), log
    cond = json.loads((out / "metrics.json").read_text())["eval"]["conditions"]["IIP / cylinder"]
    newest = result["checkpoints"][str(steps[-1])]
    assert cond["n_episodes"] == newest["episodes"]
    assert cond["rates"]["success"]["k"] == newest["success"]
    assert cond["rates"]["encounter"]["k"] == newest["encounter"]
    # the mean of the two newest actors: eval --average-last 2 reuses the script's set of it,
    # saved apart from the newest checkpoint's
    code = cli.main(
        ["eval", "--run", str(tiny_run), "--stage", "exploration", "--grid", "2", "2",
         "--seeds", "2", "--checkpoints", "last", "--chunk", str(CHUNK), "--objects",
         "--sizes", "--masses", "--no-raster", "--average-last", "2", "--out", str(out)]
    )  # fmt: skip
    assert code == 0
    reused = [line for line in capsys.readouterr().out.splitlines() if "reusing" in line]
    assert any(line.endswith(f"_step{steps[-1]}avg2_g2x2_s2.npz") for line in reused)
    cond = json.loads((out / "metrics.json").read_text())["eval"]["conditions"]["IIP / cylinder"]
    assert cond["rates"]["success"]["k"] == result["average"]["success"]
    assert cond["rates"]["encounter"]["k"] == result["average"]["encounter"]
    # more than the run kept: one line naming the setting to change
    assert cli.main(["eval", "--run", str(tiny_run), "--stage", "exploration",
                     "--average-last", "9", "--out", str(out)]) == 2  # fmt: skip
    err = capsys.readouterr().err.strip()
    assert "keep_checkpoints" in err and "\n" not in err, err


def test_a_checkpoint_trained_again_in_place_is_rolled_out_again(tiny_run, tmp_path):
    """The record cache keys a set by its run, step and placements; a checkpoint of the same
    step written later (the step deleted and retrained, a branch made in place) is newer than
    the set, which is then rolled out again instead of served."""
    import os
    import shutil

    from jaxiil.analysis.from_run import RolloutSpec, RunRecords

    run = tmp_path / "run"
    shutil.copytree(tiny_run, run)
    messages = []
    rr = RunRecords(tmp_path / "out", log=messages.append)
    stage = ro.load_stage(run, "exploration")
    spec = RolloutSpec(grid=(2, 2), seeds=2, chunk=CHUNK)
    first = rr.episodes(stage, spec)
    rr.episodes(stage, spec)
    assert sum("reusing" in m for m in messages) == 1
    newest = stage.checkpoint_dir / str(stage.steps[-1])
    (saved,) = (tmp_path / "out" / "records").iterdir()
    earlier = os.stat(newest).st_mtime - 60.0
    os.utime(saved, (earlier, earlier))  # as a set saved before the checkpoint was
    messages.clear()
    again = rr.episodes(stage, spec)
    assert any("is older than" in m for m in messages)
    assert not any("reusing" in m for m in messages)
    # the same actor here, so the same episodes: only the cache's answer differed
    np.testing.assert_array_equal(first.success, again.success)
    messages.clear()
    rr.episodes(stage, spec)  # the set saved just now is newer than the checkpoint
    assert sum("reusing" in m for m in messages) == 1


def test_the_moving_average_is_rolled_out_in_place_of_the_actor(tiny_run, tmp_path, capsys):
    """`--moving-average`: grid_checkpoints.py and `jaxiil eval` roll out the checkpoint's
    moving average of the actor (a run branched into `sac.actor_average_decay`), saved as a
    set of its own; a run without one is refused in one line naming the key."""
    import shutil

    from jaxiil.agents.checkpoint import restore_actor
    from jaxiil.agents.train import train
    from jaxiil.analysis.from_run import RolloutSpec

    run = tmp_path / "run"
    shutil.copytree(tiny_run, run)
    longer = {**TINY_RUN, "sac": {**TINY_RUN["sac"], "actor_average_decay": 0.5},
              "loop": {**TINY_RUN["loop"], "exploration_iters": 4}}  # fmt: skip
    train(config_from_dict(longer), run, ("exploration",), resume=True, progress=False)
    stage = ro.load_stage(run, "exploration", moving=True)
    assert stage.steps[-1] == 4
    average, _ = restore_actor(stage.checkpoint_dir, 4, moving=True)
    actor, _ = restore_actor(stage.checkpoint_dir, 4)
    for got, want, other in zip(jax.tree.leaves(stage.params(4)), jax.tree.leaves(average),
                                jax.tree.leaves(actor), strict=True):  # fmt: skip
        np.testing.assert_array_equal(got, want)
        assert got.shape == other.shape
    assert any(
        not np.array_equal(a, b)
        for a, b in zip(jax.tree.leaves(average), jax.tree.leaves(actor), strict=True)
    )
    assert stage.single().moving is False

    script = _grid_script()
    out = tmp_path / "results"
    spec = RolloutSpec(grid=(2, 2), seeds=2, chunk=CHUNK)
    result = script.over_checkpoints(run, 1, spec, out, "exploration", moving=True)
    assert result["moving_average"] is True and list(result["checkpoints"]) == ["4"]
    capsys.readouterr()
    code = cli.main(
        ["eval", "--run", str(run), "--stage", "exploration", "--grid", "2", "2",
         "--seeds", "2", "--checkpoints", "last", "--chunk", str(CHUNK), "--objects",
         "--sizes", "--masses", "--no-raster", "--moving-average", "--out", str(out)]
    )  # fmt: skip
    assert code == 0
    reused = [line for line in capsys.readouterr().out.splitlines() if "reusing" in line]
    assert any(line.endswith("_step4ema_g2x2_s2.npz") for line in reused), reused
    cond = json.loads((out / "metrics.json").read_text())["eval"]["conditions"]["IIP / cylinder"]
    assert cond["rates"]["success"]["k"] == result["checkpoints"]["4"]["success"]
    assert cond["rates"]["encounter"]["k"] == result["checkpoints"]["4"]["encounter"]
    assert cli.main(["eval", "--run", str(tiny_run), "--stage", "exploration",
                     "--moving-average", "--out", str(out)]) == 2  # fmt: skip
    err = capsys.readouterr().err.strip()
    assert "sac.actor_average_decay" in err and "\n" not in err, err
