"""The policy file's writer and reader refuse what breaks docs/policy_format.md."""

import json

import numpy as np
import pytest

from jaxiil.deploy.policy import NumpyPolicy
from jaxiil.deploy.policy_format import expected_shapes, read_policy_npz, write_policy_npz
from jaxiil.errors import InputError

from .helpers import random_policy


def _resave(path, out, header_change=None, drop=None):
    with np.load(path) as data:
        arrays = {k: data[k] for k in data.files}
    header = json.loads(str(arrays.pop("header")))
    header.update(header_change or {})
    if drop:
        arrays.pop(drop)
    np.savez(out, header=np.array(json.dumps(header)), **arrays)
    return out


def test_round_trip(tmp_path):
    path = random_policy(tmp_path / "p.npz", mapper=(8,))
    header, arrays = read_policy_npz(path)
    assert header["format"] == "jaxiil-policy" and header["version"] == 1
    assert set(arrays) == set(expected_shapes(header))
    assert "mapper/out/w" in arrays and arrays["actor/gru1/w_x"].shape == (16, 48)


def test_other_version_is_refused_naming_both(tmp_path):
    path = _resave(random_policy(tmp_path / "p.npz"), tmp_path / "v3.npz", {"version": 3})
    with pytest.raises(InputError, match=r"version 3 .*reads versions 1, 2"):
        NumpyPolicy.from_file(path)
    # version 2 is the gated actor's (a grasp head and the phase gate): a file that says so
    # without the gate's arrays is refused, naming the first missing one
    path = _resave(
        random_policy(tmp_path / "p.npz"), tmp_path / "v2.npz", {"version": 2, "phase_gate": True}
    )
    with pytest.raises(InputError, match=r"'actor/phase_gate/w' is missing"):
        NumpyPolicy.from_file(path)


def test_missing_array_is_named(tmp_path):
    path = _resave(random_policy(tmp_path / "p.npz"), tmp_path / "m.npz", drop="actor/gru1/w_h")
    with pytest.raises(InputError, match="'actor/gru1/w_h' is missing"):
        NumpyPolicy.from_file(path)


def test_wrong_shape_and_format_and_file(tmp_path):
    path = _resave(random_policy(tmp_path / "p.npz"), tmp_path / "s.npz", {"gru_sizes": [16, 8]})
    msg = r"'actor/gru1/w_x' has shape \(16, 48\), expected \(16, 24\)"
    with pytest.raises(InputError, match=msg):
        read_policy_npz(path)
    path = _resave(random_policy(tmp_path / "p.npz"), tmp_path / "f.npz", {"format": "other"})
    with pytest.raises(InputError, match="format is 'other'"):
        read_policy_npz(path)
    with pytest.raises(InputError, match="no such file"):
        read_policy_npz(tmp_path / "none.npz")
    np.savez(tmp_path / "nohdr.npz", x=np.zeros(3))
    with pytest.raises(InputError, match="no 0-d string array 'header'"):
        read_policy_npz(tmp_path / "nohdr.npz")


def test_writer_refuses_extra_and_bad_header(tmp_path):
    header, arrays = read_policy_npz(random_policy(tmp_path / "p.npz"))
    with pytest.raises(InputError, match="not implied by the header: actor/typo"):
        write_policy_npz(tmp_path / "x.npz", header, {**arrays, "actor/typo": np.zeros(1)})
    with pytest.raises(InputError, match="activation 'swish'"):
        write_policy_npz(tmp_path / "x.npz", {**header, "activation": "swish"}, arrays)
    assert not (tmp_path / "x.npz").exists()
