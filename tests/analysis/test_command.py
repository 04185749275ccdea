import argparse
import json
import subprocess
import sys

import pytest

from jaxiil.analysis import analyze_command, eval_command
from jaxiil.analysis.records import save_records
from jaxiil.analysis.synthetic import synthetic_records
from jaxiil.errors import InputError


def _parse(module, argv):
    parser = argparse.ArgumentParser(prog=f"jaxiil {module.__name__}")
    module.add_arguments(parser)
    return parser.parse_args(argv)


@pytest.fixture(scope="module")
def saved(tmp_path_factory):
    d = tmp_path_factory.mktemp("records")
    records, _ = synthetic_records(grid=(3, 3), per_cell=3, n_steps=50, policy="IIP", seed=8)
    save_records(records, d / "iip.npz")
    ck, _ = synthetic_records(grid=(2, 2), per_cell=2, n_steps=50, checkpoint_step=500, seed=9)
    save_records(ck, d / "ck.npz")
    return d


def test_modules_import_nothing_heavy():
    code = (
        "import sys, jaxiil.analysis.eval_command, jaxiil.analysis.analyze_command; "
        "print(sorted(m for m in ('matplotlib', 'sklearn', 'scipy', 'jax') if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_analyze_command_end_to_end(saved, tmp_path, capsys):
    args = _parse(
        analyze_command,
        [
            "--records",
            str(saved / "iip.npz"),
            "--checkpoint",
            str(saved / "ck.npz"),
            "--out",
            str(tmp_path),
            "--bootstrap",
            "20",
            "--mode-window",
            "5",
            "--k-range",
            "2",
            "5",
        ],
    )
    assert analyze_command.run(args) == 0
    assert (tmp_path / "report.md").exists() and (tmp_path / "checkpoints.png").exists()


def test_eval_command_end_to_end(saved, tmp_path):
    args = _parse(
        eval_command,
        [
            "--records",
            f"cyl={saved / 'iip.npz'}",
            "--exploration",
            f"IIP={saved / 'iip.npz'}",
            "--exploration-checkpoint",
            f"IIP={saved / 'ck.npz'}",
            "--out",
            str(tmp_path),
        ],
    )
    assert eval_command.run(args) == 0
    assert (tmp_path / "success_maps.png").exists() and (tmp_path / "exploration.png").exists()
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert list(metrics["eval"]["conditions"]) == ["cyl"]
    assert metrics["eval"]["coverage_over_training"]["IIP"][0]["step"] == 500


def test_folder_that_is_no_run_is_refused_clearly(tmp_path):
    args = _parse(analyze_command, ["--run", str(tmp_path)])
    with pytest.raises(InputError, match="no config.json"):
        analyze_command.run(args)
    args = _parse(analyze_command, ["--run", str(tmp_path / "absent")])
    with pytest.raises(InputError, match="no such folder"):
        analyze_command.run(args)


def test_bad_records_file_is_an_input_error(tmp_path):
    args = _parse(eval_command, ["--records", str(tmp_path / "absent.npz"), "--out", str(tmp_path)])
    with pytest.raises(InputError, match="absent.npz"):
        eval_command.run(args)


def test_checkpoint_without_step_is_refused(saved, tmp_path):
    args = _parse(
        analyze_command,
        [
            "--records",
            str(saved / "iip.npz"),
            "--checkpoint",
            str(saved / "iip.npz"),
            "--out",
            str(tmp_path),
        ],
    )
    with pytest.raises(InputError, match="checkpoint_step"):
        analyze_command.run(args)


def test_bad_numbers_are_refused_before_reading(tmp_path):
    args = _parse(
        analyze_command, ["--records", str(tmp_path / "absent.npz"), "--k-range", "1", "4"]
    )
    with pytest.raises(InputError, match="--k-range"):
        analyze_command.run(args)
    args = _parse(eval_command, ["--records", str(tmp_path / "absent.npz"), "--grid", "0", "3"])
    with pytest.raises(InputError, match="--grid"):
        eval_command.run(args)


def test_synthetic_writer_makes_a_loadable_file(tmp_path, capsys):
    from jaxiil.analysis import synthetic
    from jaxiil.analysis.records import load_records

    path = tmp_path / "demo.npz"
    argv = ["--out", str(path), "--grid", "2", "2", "--per-cell", "1", "--steps", "30"]
    assert synthetic.main(argv) == 0
    records = load_records(path)
    assert records.n_episodes == 4 and records.meta["synthetic"] is True
    assert "not results" in capsys.readouterr().out
