"""`jaxiil render`'s module: records an episode and writes a picture and an animation."""

from __future__ import annotations

import argparse

import jax
import jax.numpy as jnp
import pytest

from jaxiil.arm import render
from jaxiil.errors import InputError


def test_record_and_save(arm, tmp_path):
    def policy(key, k):
        return jnp.array([0.5, -1.0, 1.0, 0.0])

    rec = render.record(arm.env, arm.params, jax.random.PRNGKey(0), policy, 3, step_fn=arm.step)
    assert rec["arm"].shape == (3, 3, arm.cfg.arm.n_elem + 1)
    assert rec["imu"].shape == (3, 3, 4)
    # the base moved in +x at full speed: 2 cm per step (target), the clamp follows
    assert rec["arm"][-1][0, 0] > 0.02
    png = render.save(rec, arm.cfg, tmp_path / "end.png")
    gif = render.save(rec, arm.cfg, tmp_path / "ep.gif", fps=5)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert gif.read_bytes()[:6] in (b"GIF89a", b"GIF87a")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["end.png", "ep.gif"]  # no temp left


def test_bad_output_is_an_input_error(tmp_path):
    parser = argparse.ArgumentParser()
    render.add_arguments(parser)
    args = parser.parse_args(["--out", str(tmp_path / "x.mp4")])
    with pytest.raises(InputError, match="x.mp4"):
        render.run(args)
    args = parser.parse_args(["--out", str(tmp_path / "missing" / "x.png")])
    with pytest.raises(InputError, match="does not exist"):
        render.run(args)
