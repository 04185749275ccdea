"""Tests of the trial-log writer and reader (jaxiil/triallog.py)."""

import json
import os

import numpy as np
import pytest

from jaxiil.errors import InputError
from jaxiil.triallog import ROTATION_TOL, read_trial, read_trials, write_trial


def _rotations(rng, k):
    """(k, 36): four random proper rotations a row, from QR of Gaussian matrices."""
    q, r = np.linalg.qr(rng.normal(size=(k, 4, 3, 3)))
    q = q * np.sign(np.diagonal(r, axis1=-2, axis2=-1))[..., None, :]
    q[np.linalg.det(q) < 0] *= -1.0  # a reflection times -1 is a rotation in 3-D
    return q.reshape(k, 36)


def _trial(k=6, m=10, seed=0):
    rng = np.random.default_rng(seed)
    return dict(
        t=np.arange(k) * 0.2,
        actions=rng.uniform(-1, 1, size=(k, 4)).astype(np.float32),
        obs=_rotations(rng, k).astype(np.float32),
        base_position=rng.uniform(-0.2, 0.2, size=(k, 3)),
        imu_t=np.linspace(0, 1, m),
        imu_raw=np.concatenate(
            [rng.normal(0, 9.81, (m, 4, 3)), rng.normal(0, 0.5, (m, 4, 3))], axis=-1
        ),
        motor_present=np.zeros((k, 2), np.int32),
        event_kind=np.array(["start", "stop"]),
    )


def test_round_trip_keeps_arrays_meta_and_extras(tmp_path):
    trial = _trial()
    path = write_trial(tmp_path / "a.npz", meta={"source": "robot", "object": "stick"}, **trial)
    got = read_trial(path)
    for key, value in trial.items():
        np.testing.assert_array_equal(got[key], value)
    assert got["meta"] == {"source": "robot", "object": "stick"}
    assert not [p for p in os.listdir(tmp_path) if p.endswith(".tmp")]


def test_write_is_atomic_on_bad_input(tmp_path):
    bad = _trial()
    bad["actions"][2, 1] = 1.5
    with pytest.raises(InputError, match="actions"):
        write_trial(tmp_path / "a.npz", meta={"source": "sim"}, **bad)
    assert os.listdir(tmp_path) == []


def _write_raw(tmp_path, **arrays):
    path = tmp_path / "raw.npz"
    np.savez(path, **arrays)
    return path


@pytest.mark.parametrize(
    "mutate, key, fault",
    [
        (lambda d: d.pop("obs"), "obs", "missing"),
        (lambda d: d.update(t=d["t"][::-1].copy()), "t", "do not increase"),
        (lambda d: d.update(actions=d["actions"][:, :3]), "actions", r"shape \(6, 3\)"),
        (lambda d: d.update(base_position=d["base_position"] * 1000), "base_position", "metres"),
        (lambda d: d["obs"].__setitem__((3, 0), np.nan), "obs", "non-finite value at row 3"),
        (lambda d: d.update(obs=d["obs"] * 1.01), "obs", "not a rotation matrix"),
        (lambda d: d.update(t=d["t"].astype(np.int64)), "t", "dtype int64"),
        (lambda d: d.pop("imu_t"), "imu_t", "missing: imu_t and imu_raw come together"),
        (lambda d: d.update(imu_raw=d["imu_raw"] * 1000), "imu_raw", "m/s²"),
        (lambda d: d.update(meta=np.array('{"source": "lab"}')), "meta", "'source'"),
        (lambda d: d.update(meta=np.array("not json")), "meta", "not valid JSON"),
    ],
)
def test_reader_names_file_key_and_fault(tmp_path, mutate, key, fault):
    arrays = _trial()
    arrays["meta"] = np.array(json.dumps({"source": "sim"}))
    mutate(arrays)
    path = _write_raw(tmp_path, **arrays)
    with pytest.raises(InputError, match=fault) as info:
        read_trial(path)
    assert str(path) in str(info.value) and f"'{key}'" in str(info.value)


def test_reflection_is_not_a_rotation(tmp_path):
    arrays = _trial()
    obs = arrays["obs"].reshape(-1, 4, 3, 3)
    obs[1, 2] = -obs[1, 2]  # orthonormal but det -1
    with pytest.raises(InputError, match="row 1, IMU 2"):
        write_trial(tmp_path / "a.npz", meta={"source": "sim"}, **arrays)


def test_rotation_tolerance_accepts_float32_noise(tmp_path):
    arrays = _trial()
    arrays["obs"] = arrays["obs"] + np.float32(ROTATION_TOL / 20)
    write_trial(tmp_path / "a.npz", meta={"source": "sim"}, **arrays)


def test_missing_and_unreadable_files(tmp_path):
    with pytest.raises(InputError, match="no such file"):
        read_trial(tmp_path / "none.npz")
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(InputError, match="not a readable"):
        read_trial(tmp_path / "junk.npz")


def test_read_trials_in_name_order(tmp_path):
    for name, seed in (("b.npz", 1), ("a.npz", 2)):
        write_trial(tmp_path / name, meta={"source": "sim", "seed": seed}, **_trial(seed=seed))
    trials = read_trials(tmp_path)
    assert [t["meta"]["seed"] for t in trials] == [2, 1]
    assert trials[0]["path"].endswith("a.npz")
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match="holds no"):
        read_trials(tmp_path / "empty")
    with pytest.raises(InputError, match="not a folder"):
        read_trials(tmp_path / "nowhere")
