"""The command modules plugged into the project's dispatcher (`jaxiil.cli`), as registered."""

import pytest

from jaxiil import cli
from jaxiil.analysis import analyze_command, eval_command


@pytest.fixture()
def dispatcher(monkeypatch):
    # only these two subcommands, so the test does not depend on other packages' commands
    monkeypatch.setattr(
        cli,
        "_COMMANDS",
        {
            "eval": ("jaxiil.analysis.eval_command", eval_command.HELP),
            "analyze": ("jaxiil.analysis.analyze_command", analyze_command.HELP),
        },
    )


@pytest.mark.parametrize("command", ["eval", "analyze"])
def test_help_explains_itself(dispatcher, capsys, command):
    with pytest.raises(SystemExit) as info:
        cli.main([command, "--help"])
    assert info.value.code == 0
    out = capsys.readouterr().out
    assert "--records" in out and "--run" in out and "--out" in out


def test_bad_input_is_one_line_and_exit_code_2(dispatcher, capsys, tmp_path):
    code = cli.main(["analyze", "--records", str(tmp_path / "absent.npz"), "--out", str(tmp_path)])
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert err.startswith("jaxiil analyze: error:") and "absent.npz" in err
    assert "\n" not in err and "Traceback" not in err


def test_run_that_is_no_training_run_is_refused_with_exit_code_2(dispatcher, capsys, tmp_path):
    # an empty folder: named as not a run before anything is simulated
    assert cli.main(["eval", "--run", str(tmp_path)]) == 2
    assert "no config.json" in capsys.readouterr().err
