"""The `jaxiil train` and `jaxiil export` command modules, end to end on tiny runs."""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
from pathlib import Path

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
