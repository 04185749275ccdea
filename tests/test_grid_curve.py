"""experiments/scripts/grid_curve.py: grid counts merged per seed and pooled per window."""

import json
import sys

import pytest

from jaxiil.analysis.maps import proportion

from .scripts import load_script

gc = load_script("grid_curve")


def _result(run, rows):
    return {
        "run": run,
        "checkpoints": {
            str(step): {"episodes": 10, "success": k, "encounter": 8, "wrap": w}
            for step, (k, w) in rows.items()
        },
    }


def test_a_resumed_run_merges_with_its_shorter_run_and_windows_pool_by_hand():
    short = _result("/r/tg-s1", {3375: (1, 2), 3500: (2, 3)})
    longer = _result("/r/tglong-s1", {3500: (2, 3), 3625: (4, 5), 7000: (6, 7)})
    other = _result("/r/tglong-s2", {3625: (0, 1)})
    merged = gc.merge([("long", short), ("long", longer), ("long", other)])
    assert sorted(merged["long"]) == ["s1", "s2"]
    assert sorted(merged["long"]["s1"]) == [3375, 3500, 3625, 7000]  # 3500 once
    rows = gc.windows(merged["long"], 3500)
    assert [(w["lo"], w["hi"]) for w in rows] == [(0, 3500), (3500, 7000)]
    first, second = rows
    assert (first["success"], first["episodes"], first["checkpoints"]) == (3, 20, 2)
    assert (second["success"], second["episodes"], second["seeds"]) == (10, 30, ["s1", "s2"])
    assert (second["wrap"], second["encounter"]) == (13, 24)
    p = proportion(10, 30)
    assert second["rate"] == p["rate"] and second["ci95"] == [p["low"], p["high"]]


def test_two_files_that_are_not_one_run_are_refused():
    a = _result("/r/tg-s1", {3500: (2, 3)})
    b = _result("/r/tgx-s1", {3500: (5, 3)})
    with pytest.raises(ValueError, match="checkpoint 3500 has two different grid counts"):
        gc.merge([("x", a), ("x", b)])
    with pytest.raises(ValueError, match="must be positive"):
        gc.windows({"s1": {}}, 0)


def test_the_command_prints_the_table_and_draws_the_curve(tmp_path, monkeypatch, capsys):
    files = []
    for seed in (1, 2):
        f = tmp_path / f"g{seed}.json"
        f.write_text(json.dumps(_result(f"/r/tg-s{seed}", {125: (seed, 1), 250: (3, 2)})))
        files.append(f"base:{f}")
    png = tmp_path / "curve.png"
    monkeypatch.setattr(
        sys, "argv", ["grid_curve.py", *files, "--window", "125", "--plot", str(png)]
    )
    gc.main()
    out = capsys.readouterr().out
    assert "| base | 1-125 | 2 (2) | 3/20 | 15.0 % " in out
    assert "| base | 126-250 | 2 (2) | 6/20 | 30.0 % " in out
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    monkeypatch.setattr(sys, "argv", ["grid_curve.py", str(tmp_path / "g1.json")])
    with pytest.raises(SystemExit, match="expected LABEL:FILE"):
        gc.main()


def test_a_file_with_averaged_counts_brings_a_second_label():
    result = _result("/r/tg-s1", {3375: (1, 2), 3500: (2, 3)})
    result["averaged"] = {"k": 6, "checkpoints": {"3500": {"episodes": 10, "success": 7,
                                                           "encounter": 8, "wrap": 4}}}  # fmt: skip
    merged = gc.merge(gc.with_averaged([("tg", result)]))
    assert sorted(merged) == ["tg", "tg, mean of 6"]
    assert sorted(merged["tg"]["s1"]) == [3375, 3500]
    (only,) = gc.windows(merged["tg, mean of 6"], 3500)
    assert (only["success"], only["episodes"], only["wrap"]) == (7, 10, 4)
    assert gc.with_averaged([("tg", _result("/r/tg-s2", {125: (0, 0)}))])[1:] == []
