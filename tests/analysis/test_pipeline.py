"""End to end: synthetic records -> figures, report.md and metrics.json."""

import json

import numpy as np
import pytest

from jaxiil.analysis.maps import TrialMarks
from jaxiil.analysis.pipeline import AnalysisSettings, analyze_records, evaluate_records
from jaxiil.analysis.synthetic import synthetic_records
from jaxiil.errors import InputError

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
FAST = AnalysisSettings(
    align_before_s=6, align_after_s=8, mode_window_s=5, k_range=(2, 6), n_resamples=50
)


def _strict_json(path):
    def refuse(name):
        raise AssertionError(f"metrics.json holds {name}, which is not JSON")

    return json.loads(path.read_text(), parse_constant=refuse)


def _is_png(path):
    return path.read_bytes()[:8] == PNG_MAGIC


@pytest.fixture(scope="module")
def outputs(tmp_path_factory):
    out = tmp_path_factory.mktemp("report")
    records, truth = synthetic_records(grid=(4, 4), per_cell=4, n_steps=70, policy="IIP", seed=4)
    other, _ = synthetic_records(
        grid=(4, 4),
        per_cell=2,
        n_steps=50,
        object_name="bottle",
        p_wrap=lambda xy: (xy[:, 1] > 0).astype(float),
        seed=5,
    )
    explore = {
        kind: synthetic_records(
            grid=(1, 2),
            per_cell=1,
            n_steps=80,
            p_encounter=0.0,
            exploration=kind,
            policy=kind,
            seed=6,
        )[0]
        for kind in ("raster", "confined")
    }
    marks = TrialMarks(
        np.array([[0.1, 0.1], [-0.1, -0.1], [0.0, 0.2]]), np.array([True, False, True])
    )
    checkpoints = {
        s: synthetic_records(
            grid=(2, 2), per_cell=2, n_steps=50, checkpoint_step=s, p_wrap=p, seed=s
        )[0]
        for s, p in ((1000, 0.2), (5000, 0.9))
    }
    ev = evaluate_records(
        {"cylinder": records, "bottle": other},
        out,
        trial_marks={"cylinder": marks},
        exploration=explore,
        exploration_checkpoints={
            "IIP": {
                s: synthetic_records(
                    grid=(1, 2),
                    per_cell=1,
                    n_steps=80,
                    p_encounter=0.0,
                    exploration=kind,
                    checkpoint_step=s,
                    seed=7,
                )[0]
                for s, kind in ((100, "confined"), (900, "raster"))
            }
        },
    )
    an = analyze_records(records, out, settings=FAST, checkpoints=checkpoints)
    return out, records, truth, ev, an


def test_all_outputs_written(outputs):
    out, *_ = outputs
    for name in (
        "success_maps.png",
        "exploration.png",
        "contact_behaviour.png",
        "imu_response.png",
        "latent_probe.png",
        "wrapping_modes.png",
        "checkpoints.png",
        "exploration_training.png",
    ):
        assert _is_png(out / name), name
    assert not list(out.glob("*.tmp")), "an atomic write left its temporary file"


def test_metrics_hold_both_sections_and_the_known_answers(outputs):
    out, records, truth, _, _ = outputs
    metrics = _strict_json(out / "metrics.json")
    assert set(metrics) == {"eval", "analyze"}
    an = metrics["analyze"]
    assert an["n_episodes"] == records.n_episodes
    assert an["rates"]["success"]["k"] == int(records.success.sum())
    div = an["action_divergence"]
    assert div["ci"]["low"] <= div["mean"] <= div["ci"]["high"]
    # the planted shift (1.0 apart, noise 0.15) makes the tendon distributions nearly disjoint
    assert div["per_dimension"]["tendon 1"] > 0.8
    assert an["action_displacement"]["median"] == pytest.approx(1.0, abs=0.1)
    assert an["latent_probe"]["accuracy"] > 0.9
    assert an["latent_probe"]["n_test_episodes"] > 0
    imu = an["imu_rotation_after_window_deg"]
    assert imu and all(len(v) == 4 for v in imu.values())
    ev = metrics["eval"]
    bottle = np.array(ev["conditions"]["bottle"]["cells"]["wrap_given_encounter"], dtype=float)
    # the bottle condition wraps only in the upper half (rows are y from y_min up)
    assert np.nanmax(bottle[:2]) == 0.0 and np.nanmin(bottle[2:]) == 1.0
    assert ev["coverage"]["raster"]["mean"] > ev["coverage"]["confined"]["mean"]
    assert ev["marks"]["cylinder"]["n"] == 3
    over = ev["coverage_over_training"]["IIP"]
    assert [r["step"] for r in over] == [100, 900] and over[1]["coverage"] > over[0]["coverage"]
    share = np.array([m["cell_share"] for m in an["modes"]["modes"]], dtype=float)
    # every clustered cell's episodes are split among the modes: shares add up to one
    np.testing.assert_allclose(np.nansum(share, axis=0)[~np.isnan(share[0])], 1.0)
    assert [c["step"] for c in an["checkpoints"]] == [1000, 5000]


def test_report_quotes_the_metrics(outputs):
    out, *_ = outputs
    text = (out / "report.md").read_text()
    metrics = _strict_json(out / "metrics.json")
    an = metrics["analyze"]
    assert "Synthetic test data" in text
    assert f"**{an['action_divergence']['mean']:.3f}**" in text
    assert f"accuracy **{an['latent_probe']['accuracy']:.3f}**" in text
    assert f"**{an['modes']['k']}**" in text
    for fig in an["figures"] + metrics["eval"]["figures"]:
        assert f"]({fig})" in text
    assert "P(wrap \\| encounter)" in text  # escaped so the table keeps its columns


def test_rerunning_one_section_keeps_the_other(outputs, tmp_path):
    out, records, *_ = outputs
    # no encounter and no latents: the analyze section is cheap (nothing to draw)
    small, _ = synthetic_records(
        grid=(2, 2), per_cell=5, n_steps=30, latent_dim=0, p_encounter=0.0, seed=1
    )
    evaluate_records({"first": records}, tmp_path)
    analyze_records(small, tmp_path, settings=FAST)
    evaluate_records({"second": small}, tmp_path)
    metrics = _strict_json(tmp_path / "metrics.json")
    assert metrics["analyze"]["n_episodes"] == 20
    assert list(metrics["eval"]["conditions"]) == ["second"]


def test_missing_latents_and_encounters_are_reported_not_fatal(tmp_path):
    records, _ = synthetic_records(
        grid=(2, 2), per_cell=2, n_steps=40, latent_dim=0, p_encounter=0.0, seed=0
    )
    an = analyze_records(records, tmp_path, settings=FAST)
    assert "no latent state" in an["latent_probe"]["skipped"]
    assert "encounter" in an["action_divergence"]["skipped"]
    assert "encounter" in an["modes"]["skipped"]
    assert not (tmp_path / "latent_probe.png").exists()
    assert "Skipped:" in (tmp_path / "report.md").read_text()


def test_eval_errors():
    records, _ = synthetic_records(grid=(2, 2), per_cell=1, n_steps=30, seed=0)
    with pytest.raises(InputError, match="no record sets"):
        evaluate_records({}, "/tmp/unused")
    with pytest.raises(InputError, match="unknown condition"):
        evaluate_records(
            {"a": records},
            "/tmp/unused",
            trial_marks={"b": TrialMarks(np.zeros((1, 2)), np.ones(1))},
        )
