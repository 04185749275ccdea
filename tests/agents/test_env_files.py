"""A run remembers the env config files it names, and a later change to one is an error."""

from __future__ import annotations

import pytest

from jaxiil.agents import env_files, program
from jaxiil.agents.config import config_from_dict
from jaxiil.errors import InputError


def test_referenced_files_are_found_in_nested_options(tmp_path):
    a, b = tmp_path / "a.yaml", tmp_path / "b.yaml"
    a.write_text("arm: {}\n")
    b.write_text("arm: {}\n")
    options = {"config": str(a), "base": {"name": "x", "config": str(b)}, "other": [1, {}]}
    assert env_files.referenced_files(options) == [str(a), str(b)]
    assert env_files.referenced_files({"config": str(tmp_path / "missing.yaml")}) == []


def test_a_changed_env_file_is_caught_on_resume_and_on_reading_the_run(tmp_path):
    arm = tmp_path / "arm.yaml"
    arm.write_text("object: {mass: 0.1}\n")
    cfg = config_from_dict({"env": {"name": "blind_grasp", "config": str(arm)}})
    run = tmp_path / "run"
    program._check_run_config(cfg, run)  # the first invocation records the file
    copy = next((run / env_files.COPIES).iterdir())
    assert copy.read_text() == arm.read_text()
    env_files.check(run)  # unchanged: fine
    program._check_run_config(cfg, run)  # a resume with the same file: fine
    arm.write_text("object: {mass: 0.5}\n")
    with pytest.raises(InputError, match=r"arm.yaml changed since the run was trained"):
        env_files.check(run)
    with pytest.raises(InputError, match=r"arm.yaml changed"):
        program._check_run_config(cfg, run)
    arm.unlink()
    with pytest.raises(InputError, match=r"arm.yaml it was trained with is missing"):
        env_files.check(run)


def test_an_edited_comment_or_layout_is_the_same_task_and_passes(tmp_path):
    arm = tmp_path / "arm.yaml"
    arm.write_text("object: {mass: 0.1}  # kg\n")
    cfg = config_from_dict({"env": {"name": "blind_grasp", "config": str(arm)}})
    run = tmp_path / "run"
    program._check_run_config(cfg, run)
    arm.write_text("# a header written after the run\nobject:\n  mass: 0.1\n")
    env_files.check(run)  # the same data: fine
    program._check_run_config(cfg, run)
    arm.write_text("# a header written after the run\nobject:\n  mass: 0.10001\n")
    with pytest.raises(InputError, match=r"arm.yaml changed since the run was trained"):
        env_files.check(run)
    arm.write_text("object: {mass: 0.1\n")  # no longer YAML: a change, not a crash
    with pytest.raises(InputError, match=r"arm.yaml changed since the run was trained"):
        env_files.check(run)


def test_a_run_without_a_record_or_without_files_passes(tmp_path):
    env_files.check(tmp_path)  # a run from before the record
    cfg = config_from_dict({"env": {"name": "point_mass"}})
    program._check_run_config(cfg, tmp_path / "run")
    env_files.check(tmp_path / "run")
    assert (tmp_path / "run" / env_files.RECORD).read_text().strip() in ("{}",)


def test_a_run_from_before_a_new_config_key_still_resumes(tmp_path):
    """config.json of an older version lacks loop.env_kernel: at its default that is no change;
    at another value it is (the run was trained with the default)."""
    import json

    cfg = config_from_dict({"env": {"name": "point_mass"}})
    run = tmp_path / "run"
    program._check_run_config(cfg, run)
    old = json.loads((run / "config.json").read_text())
    del old["loop"]["env_kernel"]
    (run / "config.json").write_text(json.dumps(old))
    (run / "exploration" / "checkpoints" / "5").mkdir(parents=True)  # a started stage
    program._check_run_config(cfg, run)  # default value: fine
    (run / "config.json").write_text(json.dumps(old))
    other = config_from_dict({"env": {"name": "point_mass"}, "loop": {"env_kernel": "xla"}})
    with pytest.raises(InputError, match="loop.env_kernel"):
        program._check_run_config(other, run)
