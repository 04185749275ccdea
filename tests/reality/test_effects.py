"""The effects library: names, ranges, parsing, the YAML form, the resolved parameters."""

import math

import numpy as np
import pytest

from jaxiil.errors import InputError
from jaxiil.reality import effect_params as ep
from jaxiil.reality import rotations
from jaxiil.reality.effects import (
    NAMES,
    SPECS,
    effects_from_dict,
    effects_from_meta,
    parse_effects,
)


def test_the_eleven_effects_of_the_issue_are_there_with_units_and_ranges():
    assert set(NAMES) == {
        "imu_misalignment", "imu_filter", "sensor_latency", "tendon_friction", "tendon_slack",
        "actuator_latency", "base_lag", "stiffness", "damping", "precurvature", "imu_mass",
    }  # fmt: skip
    for s in SPECS.values():
        assert s.unit and s.meaning
        assert s.allowed[0] <= s.plausible[0] <= s.plausible[1] <= s.allowed[1]


def test_parse_reads_names_and_values():
    e = parse_effects("stiffness=0.3, imu_misalignment=4", seed=7)
    assert e.magnitudes == {"stiffness": 0.3, "imu_misalignment": 4.0} and e.seed == 7
    assert parse_effects("").magnitudes == {} and parse_effects("none").magnitudes == {}


@pytest.mark.parametrize(
    "text, match",
    [
        ("stiffnes=0.3", "unknown effect 'stiffnes'; known effects: imu_misalignment"),
        ("stiffness", "not NAME=VALUE"),
        ("stiffness=abc", "stiffness: magnitude must be a number"),
        ("sensor_latency=900", r"sensor_latency: magnitude 900 ms is outside .*\[0, 400\] ms"),
        ("stiffness=-0.9", r"stiffness: .*outside its allowed range \[-0.8, 3\]"),
        ("damping=nan", "damping"),
        ("imu_mass=1,imu_mass=2", "given twice"),
    ],
)
def test_parse_errors_name_the_effect_and_the_range(text, match):
    with pytest.raises(InputError, match=match):
        parse_effects(text)


def test_yaml_form_options_and_errors():
    e = effects_from_dict(
        {
            "seed": 3,
            "effects": {
                "precurvature": {"magnitude": 0.8, "direction_deg": 90.0},
                "imu_filter": {"magnitude": 0.5, "beta": 0.1},
                "base_lag": 0.2,
            },
        }
    )
    p = ep.resolve(e)
    np.testing.assert_allclose(np.asarray(p.precurvature), [0.0, 0.8], atol=1e-6)
    assert float(p.beta) == pytest.approx(0.1) and float(p.filter_on) == 1.0
    assert effects_from_meta({"effects": e.to_meta()}) == e
    with pytest.raises(InputError, match="precurvature.colour is unknown"):
        effects_from_dict({"effects": {"precurvature": {"magnitude": 1, "colour": 2}}})
    with pytest.raises(InputError, match="unknown key"):
        effects_from_dict({"effect": {}})


def test_resolved_units_and_seeded_draws():
    p = ep.resolve(parse_effects("imu_misalignment=6,sensor_latency=50,imu_mass=4", seed=1))
    angles = np.degrees(np.linalg.norm(rotations.np_log(np.asarray(p.mount)), axis=-1))
    np.testing.assert_allclose(angles, 6.0, atol=1e-4)
    assert float(p.sensor_latency) == pytest.approx(0.05) and float(p.imu_mass) == pytest.approx(
        0.004
    )
    q = ep.resolve(parse_effects("imu_misalignment=6", seed=2))
    assert not np.allclose(np.asarray(p.mount), np.asarray(q.mount))  # axes from the seed
    r = ep.resolve(parse_effects("imu_misalignment=6", seed=1))
    np.testing.assert_array_equal(np.asarray(p.mount), np.asarray(r.mount))


def test_scalar_round_trip_through_with_scalar():
    base = ep.resolve(parse_effects("imu_misalignment=3,precurvature=0.5,imu_filter=1", seed=4))
    for name, value in [
        ("imu_misalignment", 5.0), ("precurvature", 1.2), ("imu_filter", 0.7),
        ("tendon_slack", 2.0), ("actuator_latency", 80.0), ("stiffness", -0.3),
    ]:  # fmt: skip
        assert ep.scalar_of(ep.with_scalar(base, name, value), name) == pytest.approx(
            value, rel=1e-4
        )
    assert math.isclose(ep.scalar_of(ep.nominal_effects(), "stiffness"), 0.0)


def test_the_shipped_effects_file_loads():
    from pathlib import Path

    from jaxiil.reality.effects import effects_from_yaml

    path = Path(__file__).resolve().parents[2] / "experiments/configs/reality_effects.yaml"
    e = effects_from_yaml(path)
    assert set(e.active()) == set(NAMES)
    for name, value in e.magnitudes.items():
        lo, hi = SPECS[name].plausible
        assert lo <= value <= hi
