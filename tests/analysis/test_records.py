import dataclasses
import json

import numpy as np
import pytest

from jaxiil.analysis.records import EpisodeRecords, concatenate, load_records, save_records
from jaxiil.errors import InputError


def _fields(records):
    return {f.name: getattr(records, f.name) for f in dataclasses.fields(records)}


def test_save_load_round_trip(tmp_path, small_set):
    records, _ = small_set
    path = tmp_path / "r.npz"
    save_records(records, path)
    back = load_records(path)
    for name, value in _fields(records).items():
        if name == "meta":
            assert back.meta == records.meta
        else:
            np.testing.assert_array_equal(getattr(back, name), value, err_msg=name)
    assert not list(tmp_path.glob("*.tmp")), "the atomic save left its temporary file"


@pytest.mark.parametrize(
    "field, make_bad, words",
    [
        ("actions", lambda a: a[..., :3], ["actions", "size 4"]),
        ("positions", lambda a: a[:, :, :-2], ["positions", "n_elem + 1"]),
        ("success", lambda a: a[:-1], ["success", "E"]),
        ("actions", lambda a: a * 3.0, ["actions", "[-1, 1]"]),
        ("contact_force", lambda a: -a - 1.0, ["contact_force", "negative"]),
        ("obs", lambda a: np.where(True, np.nan, a), ["obs", "non-finite"]),
        ("phase", lambda a: np.zeros_like(a), ["phase", "encounter_step"]),
        (
            "valid",
            lambda a: np.concatenate([a[:, :1], np.zeros_like(a[:, 1:2]), a[:, 2:]], 1),
            ["valid", "prefix"],
        ),
        ("encounter_location", lambda a: np.full_like(a, 0.5), ["encounter_location", "NaN"]),
        ("wrapped", lambda a: np.ones_like(a), ["wrapped", "without an encounter"]),
    ],
)
def test_validation_names_field_and_fault(small_set, field, make_bad, words):
    records, _ = small_set
    fields = _fields(records)
    fields[field] = make_bad(fields[field])
    with pytest.raises(InputError) as info:
        EpisodeRecords(**fields)
    for word in words:
        assert word in str(info.value)


def test_success_without_wrap_is_refused(small_set):
    records, _ = small_set
    fields = _fields(records)
    fields["wrapped"] = np.zeros_like(records.wrapped)
    fields["success"] = records.encountered.copy()
    with pytest.raises(InputError, match="success.*without a wrap"):
        EpisodeRecords(**fields)


@pytest.mark.parametrize(
    "change, words",
    [
        (lambda m: m.pop("workspace"), "workspace"),
        (lambda m: m.update(control_hz=0), "control_hz"),
        (lambda m: m.update(workspace=[1, 0, 0, 1]), "x_min < x_max"),
        (lambda m: m.update(checkpoint_step=-3), "checkpoint_step"),
    ],
)
def test_meta_validation(small_set, change, words):
    records, _ = small_set
    meta = dict(records.meta)
    change(meta)
    with pytest.raises(InputError, match=words):
        dataclasses.replace(records, meta=meta)


def test_loader_names_file_and_key(tmp_path, small_set):
    records, _ = small_set
    arrays = records.to_arrays()
    del arrays["latents"]
    np.savez(tmp_path / "missing.npz", **arrays)
    with pytest.raises(InputError, match=r"missing\.npz.*missing key\(s\) latents"):
        load_records(tmp_path / "missing.npz")

    arrays = records.to_arrays()
    arrays["tip_xy"] = arrays["tip_xy"][..., :1]
    np.savez(tmp_path / "bad.npz", **arrays)
    with pytest.raises(InputError, match=r"bad\.npz: tip_xy"):
        load_records(tmp_path / "bad.npz")

    arrays = records.to_arrays()
    arrays["meta"] = np.array("{not json")
    np.savez(tmp_path / "meta.npz", **arrays)
    with pytest.raises(InputError, match="meta.*JSON"):
        load_records(tmp_path / "meta.npz")

    with pytest.raises(InputError, match="no such"):
        load_records(tmp_path / "absent.npz")


def test_padding_values_are_ignored(small_set):
    records, _ = small_set
    fields = _fields(records)
    obs = fields["obs"].copy()
    obs[~records.valid] = np.nan  # padded steps may hold anything
    fields["obs"] = obs
    EpisodeRecords(**fields)
    assert np.any(~records.valid), "the fixture should have ragged episodes"


def test_subset_and_concatenate(small_set):
    records, _ = small_set
    a = records.subset(np.arange(10))
    b = records.subset(records.encountered)
    both = concatenate([a, b])
    assert both.n_episodes == 10 + int(records.encountered.sum())
    np.testing.assert_array_equal(both.success[:10], records.success[:10])
    assert json.dumps(both.meta) == json.dumps(a.meta)


def test_concatenate_refuses_mixed_conditions(small_set):
    records, _ = small_set
    other = dataclasses.replace(records, meta=dict(records.meta, object="bottle"))
    with pytest.raises(InputError, match="meta.object"):
        concatenate([records, other])
