"""experiments/scripts/search_probe.py's `--plan` overrides (the probe itself needs a run)."""

import pytest

from .scripts import load_script


def _script():
    return load_script("search_probe")


def test_a_plan_override_takes_its_fields_type_and_a_wrong_field_is_named():
    m = _script()
    plan = m.parse_plan(["root=0.07", "sweep_steps=20"])
    assert plan == {"root": 0.07, "sweep_steps": 20}
    assert isinstance(plan["sweep_steps"], int) and isinstance(plan["root"], float)
    for bad in ("rooot=0.07", "root", "elbow_dir=1"):  # unknown, no value, not a scalar
        with pytest.raises(SystemExit, match=f"--plan '{bad}'.*keep_out"):
            m.parse_plan([bad])
    with pytest.raises(SystemExit, match="sweep_steps takes a value of type int"):
        m.parse_plan(["sweep_steps=2.5"])
