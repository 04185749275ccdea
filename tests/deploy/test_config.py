"""The robot config: the example file loads, and every bad key is named."""

from pathlib import Path

import pytest
import yaml

from jaxiil.deploy.config import load_config, parse_config
from jaxiil.errors import InputError

EXAMPLE = Path(__file__).resolve().parents[2] / "experiments" / "robot.yaml"


def _example():
    return yaml.safe_load(EXAMPLE.read_text())


def test_example_config_loads_with_the_papers_values():
    cfg = load_config(EXAMPLE)
    assert cfg.trial.duration_s == 140.0 and cfg.trial.control_hz == 1.0
    assert cfg.motors.send_hz == 5.0 and len(cfg.motors.servos) == 2
    assert cfg.motors.servos[1].ticks_per_unit == -600.0
    assert cfg.base.adapter == "dry-run" and cfg.base.workspace.z == (0.0, 0.3)


def test_every_key_of_the_example_is_commented():
    for n, line in enumerate(EXAMPLE.read_text().splitlines(), 1):
        stripped = line.strip()
        if stripped and not stripped.startswith("#") and ":" in stripped:
            assert "#" in line, f"robot.yaml line {n} has no comment: {line!r}"


@pytest.mark.parametrize(
    "edit, message",
    [
        (lambda d: d["imu"].update(colour="red"), "unknown key 'imu.colour'"),
        (lambda d: d["motors"].pop("port"), "'motors.port' is required"),
        (lambda d: d["trial"].update(duration_s="long"), "'trial.duration_s' must be float"),
        (lambda d: d["trial"].update(control_hz=0), "'trial.control_hz' = 0.0 is out of range"),
        (lambda d: d["motors"]["servos"][1].update(center=5000), "center 5000 outside"),
        (lambda d: d["motors"]["servos"].pop(), "must list 2 servos"),
        (lambda d: d["motors"]["servos"][1].update(id=1), "both servos have id 1"),
        (lambda d: d["base"].update(adapter="ros"), "'base.adapter' = 'ros' is out of range"),
        (lambda d: d["base"]["workspace"].update(x=[0.1, 0.2]), "must contain 0"),
        (lambda d: d["trial"]["lift"].update(height_m=1.0), "above the workspace"),
        (lambda d: d.pop("imu"), "section 'imu' is required"),
        (lambda d: d["trial"].update(calibration_s=True), "must be float"),
        (
            lambda d: d["imu"].update(first_frame_timeout_s=0),
            "'imu.first_frame_timeout_s' = 0.0 is out of range",
        ),
    ],
)
def test_bad_configs_name_the_key(edit, message):
    data = _example()
    edit(data)
    with pytest.raises(InputError, match=message):
        parse_config(data)


def test_file_errors_name_the_file(tmp_path):
    with pytest.raises(InputError, match="no such file"):
        load_config(tmp_path / "none.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("trial: [unclosed\n")
    with pytest.raises(InputError, match="bad.yaml: not valid YAML"):
        load_config(bad)
    bad.write_text("imu: {port: /dev/x, beta: -1}\n")
    with pytest.raises(InputError, match=r"robot config .*bad.yaml: 'imu.beta'"):
        load_config(bad)
