"""The `jaxiil train` and `jaxiil export` command modules, end to end on tiny runs."""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from jaxiil.agents import command, export_command
from jaxiil.agents.config import config_to_dict
from jaxiil.agents.metrics import read_csv
from jaxiil.errors import InputError

from .conftest import make_cfg

REPO = Path(__file__).resolve().parents[2]


def _args(module, argv):
    parser = argparse.ArgumentParser()
    module.add_arguments(parser)
    return parser.parse_args(argv)


def _write(tmp_path, cfg, name="cfg.yaml"):
    path = tmp_path / name
    path.write_text(yaml.safe_dump(config_to_dict(cfg)))
    return path


def test_command_modules_import_no_jax():
    code = (
        "import sys; import jaxiil.agents.command, jaxiil.agents.export_command; "
        "print('jax' in sys.modules)"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, check=True
    )
    assert out.stdout.strip() == "False"


def test_wrong_key_is_named_before_training(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("sac:\n  batch_sise: 8\n")
    with pytest.raises(InputError, match="sac.batch_sise"):
        command.run(_args(command, ["--config", str(bad), "--out", str(tmp_path / "r")]))
    good = _write(tmp_path, make_cfg())
    with pytest.raises(InputError, match="does not exist"):
        command.run(
            _args(command, ["--config", str(good), "--out", str(tmp_path / "nope"), "--resume"])
        )


# orbax sometimes leaves an asyncio read behind a restore (as in test_checkpoint); harmless
@pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")
def test_train_both_stages_then_export(tmp_path, capsys):
    """Exploration, then IIL with its schedule (linear from 1 to 0 over 16 updates); the share of
    phase-0 transitions assigned to the exploration objective follows the schedule."""
    cfg = make_cfg(loop={"exploration_iters": 4, "iil_iters": 8, "eval_every": 4})
    path = _write(tmp_path, cfg)
    run = tmp_path / "run"
    argv = ["--config", str(path), "--out", str(run), "--seed", "3", "--no-progress"]
    assert command.run(_args(command, argv)) == 0
    assert "iil: 8 iterations" in capsys.readouterr().out
    for stage in ("exploration", "iil"):
        assert (run / stage / "complete.json").exists()
        assert (run / stage / "curves.png").stat().st_size > 1000
    assert json.loads((run / "config.json").read_text())["seed"] == 3
    rows = read_csv(run / "iil/metrics.csv")
    # 4 updates per iteration after 2 warm-up iterations: updates 0..3 at iteration 3, ...
    for it, share, assigned in zip(
        rows["iteration"], rows["exploration_share"], rows["exploration_assigned"], strict=True
    ):
        if it <= 2:
            assert math.isnan(share)
            continue
        first = 4 * (it - 3)
        expected = sum(max(1.0 - (first + k) / 16, 0.0) for k in range(4)) / 4
        assert share == pytest.approx(expected, abs=1e-5)
        assert abs(assigned - share) < 0.2  # per-transition draws of a batch of 16 x 8
    assert not math.isnan(rows["eval_success"][-1])
    # resuming a finished run does nothing more and succeeds
    assert command.run(_args(command, argv + ["--resume"])) == 0
    with pytest.raises(InputError, match="--resume"):
        command.run(_args(command, argv))

    out = tmp_path / "policy.npz"
    assert export_command.run(_args(export_command, ["--run", str(run), "--out", str(out)])) == 0
    from jaxiil.deploy.policy_format import read_policy_npz

    header, _ = read_policy_npz(out)
    assert header["source"]["stage"] == "iil" and header["act_dim"] == 1


def test_iil_stage_needs_a_completed_exploration_stage(tmp_path):
    path = _write(tmp_path, make_cfg())
    with pytest.raises(InputError, match="no completed exploration stage"):
        command.run(
            _args(
                command,
                [
                    "--config",
                    str(path),
                    "--out",
                    str(tmp_path / "r"),
                    "--stage",
                    "iil",
                    "--no-progress",
                ],
            )
        )


def test_the_iil_stage_trains_against_the_reference_of_another_run(tmp_path, capsys):
    """`--reference RUN`: a reference trained under one config serves the iil stage of another,
    which that run directory would refuse (its replay section differs). The stage is copied into
    --out, the iil stage alone runs against it exactly as against those actor weights handed to
    the stage directly, a resume with the same reference goes on, and each wrong use is refused,
    naming what is wrong, before anything is written."""
    from jaxiil.agents import checkpoint, program
    from jaxiil.agents.envs import make_env

    def train(config, out, *extra, seed="1"):
        argv = ["--config", str(config), "--out", str(out), "--no-progress", "--seed", seed]
        return command.run(_args(command, argv + list(extra)))

    ref, run = tmp_path / "ref", tmp_path / "run"
    ref_path = _write(tmp_path, make_cfg(loop={"exploration_iters": 3}), "ref.yaml")
    assert train(ref_path, ref, "--stage", "exploration") == 0
    iil_cfg = make_cfg(replay={"capacity": 128}, loop={"iil_iters": 3}, seed=1)
    iil_path = _write(tmp_path, iil_cfg, "iil.yaml")
    with pytest.raises(InputError, match="replay.capacity changed"):  # why --reference exists
        train(iil_path, ref, "--stage", "iil")

    assert train(iil_path, run, "--reference", str(ref)) == 0  # the iil stage alone
    assert "iil: 3 iterations" in capsys.readouterr().out
    assert not (run / ".exploration.partial").exists()
    for name in ("complete.json", "network.json"):
        assert (run / "exploration" / name).read_bytes() == (
            ref / "exploration" / name
        ).read_bytes()
    # a resumed source stage appends to its metrics.csv in place: the copy must not follow it
    assert not (run / "exploration/metrics.csv").samefile(ref / "exploration/metrics.csv")
    actor, step = checkpoint.restore_actor(ref / "exploration/checkpoints")
    assert step == 3
    # the same stage run in-process against the reference's weights: the same losses, bit for bit
    env = make_env(iil_cfg.env.name, iil_cfg.env.kwargs)
    program.run_stage(iil_cfg, env, "iil", tmp_path / "direct", False, actor, False)
    got, want = read_csv(run / "iil/metrics.csv"), read_csv(tmp_path / "direct/metrics.csv")
    for column in ("actor_exploration_loss", "critic_loss", "return"):
        np.testing.assert_array_equal(got[column], want[column])
    assert np.nanmax(got["actor_exploration_loss"]) > 0
    assert train(iil_path, run, "--reference", str(ref), "--resume") == 0  # goes on: done

    other = tmp_path / "other"  # another reference: not this run's
    assert train(ref_path, other, "--stage", "exploration", seed="2") == 0
    with pytest.raises(InputError, match="already holds another exploration stage"):
        train(iil_path, run, "--reference", str(other), "--resume")
    sac_path = _write(tmp_path, make_cfg(iil={"start": 0.0, "floor": 0.0}), "sac.yaml")
    small_path = _write(tmp_path, make_cfg(network={"gru_sizes": [8]}), "small.yaml")
    refusals = [
        (iil_path, ["--reference", str(run / "iil")], "no completed exploration stage"),
        (iil_path, ["--reference", str(tmp_path / "nowhere")], "does not exist"),
        (iil_path, ["--reference", str(ref), "--stage", "both"], "use it with --stage iil"),
        (sac_path, ["--reference", str(ref)], "uses no exploration reference"),
        (small_path, ["--reference", str(ref)], r"gru_sizes \[16\] \(this config: \[8\]\)"),
    ]
    for i, (config, extra, message) in enumerate(refusals):
        with pytest.raises(InputError, match=message):
            train(config, tmp_path / f"refused{i}", *extra)
        assert not (tmp_path / f"refused{i}").exists()
