"""The scenario file contract and the `jaxiil rod-sim` command."""

import subprocess
import sys
import textwrap

import numpy as np
import pytest

from jaxiil.errors import InputError
from jaxiil.rod.scenario import parse_scenario
from jaxiil.yamlio import loads

GOOD = """
rod:  {n_elem: 10, length: 0.30, radius: 0.012, density: 1100.0, youngs_modulus: 1.0e6}
sim:  {dt: 1.0e-4, duration: 0.02, save_every: 50, damping: 1.0}
loads:
  - {kind: tip_force, value: [0.01, 0, 0]}
obstacles:
  - {kind: plane, point: [0, 0, -0.35], normal: [0, 0, 1]}
"""


def test_a_good_scenario_parses_with_yaml_1_2_numbers():
    sc = parse_scenario(loads(GOOD))
    assert sc.rod.youngs_modulus == 1.0e6 and sc.rod.shear_modulus == pytest.approx(1e6 / 3)
    assert sc.sim.n_saves == 4 and sc.boundary == "clamped"


@pytest.mark.parametrize(
    "edit, message",
    [
        (("rod", "colour", 1), "unknown key rod.colour"),
        (("rod", "radius", -0.01), "rod.radius must be > 0"),
        (("rod", "radius", "thick"), "rod.radius must be a number"),
        (("sim", "dt", None), "missing key sim.dt"),
        (("sim", "dt", 5.0e-3), "beyond the stable limit"),
        (("rod", "direction", [0, 0]), "rod.direction must be a list of 3 numbers"),
        ((None, "boundary", "glued"), "boundary must be one of"),
    ],
)
def test_bad_scenarios_are_named(edit, message):
    data = loads(GOOD)
    section, key, value = edit
    target = data if section is None else data[section]
    if value is None:
        del target[key]
    else:
        target[key] = value
    with pytest.raises(InputError, match=message):
        parse_scenario(data)


def test_n100_at_dt_1e4_is_refused_before_it_blows_up():
    data = loads(GOOD)
    data["rod"]["n_elem"] = 100
    with pytest.raises(InputError, match="stable limit"):
        parse_scenario(data)


def test_rod_sim_command_writes_the_trajectory_contract(tmp_path):
    path = tmp_path / "s.yaml"
    path.write_text(textwrap.dedent(GOOD))
    out, png = tmp_path / "traj.npz", tmp_path / "rod.png"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "jaxiil.cli",
            "rod-sim",
            str(path),
            "--out",
            str(out),
            "--plot",
            str(png),
        ],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 0, proc.stderr
    traj = np.load(out)
    assert traj["t"].shape == (5,)
    assert traj["positions"].shape == (5, 11, 3)
    assert traj["directors"].shape == (5, 10, 3, 3)
    assert traj["contact_forces"].shape == (5, 10, 3)
    # rows of the directors: d3 is the tangent, along -z for the hanging rod at t = 0
    np.testing.assert_allclose(traj["directors"][0, :, 2], [[0, 0, -1]] * 10, atol=1e-6)
    assert png.stat().st_size > 1000


def test_rod_sim_bad_input_is_one_line_and_exit_code_2(tmp_path):
    path = tmp_path / "s.yaml"
    path.write_text(GOOD.replace("radius: 0.012", "radius: -1"))
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "jaxiil.cli",
            "rod-sim",
            str(path),
            "--out",
            str(tmp_path / "t.npz"),
        ],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 2
    assert proc.stderr.strip().count("\n") == 0 and "rod.radius must be > 0" in proc.stderr
    assert "Traceback" not in proc.stderr
