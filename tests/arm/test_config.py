"""The arm config: YAML loading, ranges, and clear errors naming the bad key."""

from __future__ import annotations

from pathlib import Path

import pytest

from jaxiil.arm import config as C
from jaxiil.errors import InputError

DEFAULT = Path(__file__).resolve().parents[2] / "experiments" / "configs" / "arm_default.yaml"


def test_default_file_is_the_default_config_and_every_key_is_commented():
    assert C.load(DEFAULT) == C.ArmEnvConfig()
    for line in DEFAULT.read_text().splitlines():
        if line.startswith("  ") and ":" in line:
            assert "#" in line, f"uncommented key: {line.strip()}"
    # and every field of the config appears in the file
    text = DEFAULT.read_text()
    for section, cls in C.SECTIONS.items():
        for name in cls.__dataclass_fields__:
            assert f"  {name}:" in text, f"{section}.{name} missing from {DEFAULT.name}"


@pytest.mark.parametrize(
    "data,where",
    [
        ({"arm": {"lenght": 0.3}}, "arm.lenght"),
        ({"armm": {}}, "armm"),
        ({"tendons": {"routing": "spiral"}}, "tendons.routing"),
        ({"arm": {"length": [0.2, 0.3]}}, "arm.length"),
        ({"object": {"mass": [0.3, 0.1]}}, "object.mass"),
        ({"object": {"mass": -1.0}}, "object.mass"),
        ({"task": {"samples_per_step": 3}}, "task.samples_per_step"),
        ({"arm": {"n_elem": 2.5}}, "arm.n_elem"),
        ({"tendons": {"offset": 0.02}}, "tendons.offset"),
        ({"sensors": {"imu_fractions": [0.5, 0.2, 0.7, 0.9]}}, "sensors.imu_fractions"),
    ],
)
def test_bad_input_names_the_key(data, where):
    with pytest.raises(InputError, match=where.replace(".", r"\.")):
        C.from_dict(data)


def test_ranges_only_where_randomisable_and_derived_values():
    cfg = C.from_dict(
        {
            "object": {"mass": [0.05, 0.2], "radius": 0.03},
            "task": {"control_hz": 10.0, "task_time": 3.0},
        }
    )
    assert cfg.object.mass == (0.05, 0.2) and cfg.object.radius == 0.03
    assert cfg.task.substeps == 1000 and cfg.task.task_steps == 30
    assert cfg.task.episode_steps == 30 + 30
    assert C.from_dict(C.to_dict(cfg)) == cfg


def test_missing_or_broken_file_is_an_input_error(tmp_path):
    with pytest.raises(InputError, match="cannot read"):
        C.load(tmp_path / "nope.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("arm: [1, 2\n")
    with pytest.raises(InputError, match="not valid YAML"):
        C.load(bad)
