"""Checkpoints: a restored run continues bit for bit; resume after a crash or a kill -9."""

from __future__ import annotations

import csv
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import jax
import numpy as np
import pytest
import yaml

from jaxiil.agents import checkpoint, metrics, program
from jaxiil.agents.config import config_to_dict
from jaxiil.errors import InputError

from .conftest import make_cfg

REPO = Path(__file__).resolve().parents[2]
TIMING = {"wall_s", "env_steps_per_s", "updates_per_s"}


def _csv(path):
    with open(path, newline="") as f:
        return [{k: v for k, v in r.items() if k not in TIMING} for r in csv.DictReader(f)]


def _assert_same_state(a, b, rtol=None, atol=0.0):
    """Every leaf of two states equal (PRNG keys by their data), or close to `rtol`/`atol`."""
    la, lb = jax.tree.leaves(a), jax.tree.leaves(b)
    assert len(la) == len(lb)
    for x, y in zip(la, lb, strict=True):
        if jax.dtypes.issubdtype(x.dtype, jax.dtypes.prng_key):
            x, y = jax.random.key_data(x), jax.random.key_data(y)
        if rtol is None:
            np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
        else:
            np.testing.assert_allclose(np.asarray(x), np.asarray(y), rtol=rtol, atol=atol)


def test_restored_checkpoint_continues_bit_for_bit(tmp_path, monkeypatch):
    cfg = make_cfg(loop={"exploration_iters": 8, "checkpoint_every": 3, "eval_every": 4})
    full = program.train(cfg, tmp_path / "full", ("exploration",))["exploration"]["state"]

    # a run that dies at iteration 5, after its checkpoint at 3
    real_write = metrics.CsvLog.write

    def dying_write(self, row):
        real_write(self, row)
        if row["iteration"] == 5:
            raise KeyboardInterrupt

    monkeypatch.setattr(metrics.CsvLog, "write", dying_write)
    with pytest.raises(KeyboardInterrupt):
        program.train(cfg, tmp_path / "cut", ("exploration",))
    monkeypatch.setattr(metrics.CsvLog, "write", real_write)
    ckpt_dir = tmp_path / "cut/exploration/checkpoints"
    assert checkpoint.Checkpointer(ckpt_dir, 2).latest_step() == 3
    assert len(_csv(tmp_path / "cut/exploration/metrics.csv")) == 5

    with pytest.raises(InputError, match="--resume"):
        program.train(cfg, tmp_path / "cut", ("exploration",))
    resumed = program.train(cfg, tmp_path / "cut", ("exploration",), resume=True)
    _assert_same_state(full, resumed["exploration"]["state"])
    assert _csv(tmp_path / "full/exploration/metrics.csv") == _csv(
        tmp_path / "cut/exploration/metrics.csv"
    )
    # only the newest keep_checkpoints are kept, and the network config sits beside them
    assert checkpoint.Checkpointer(ckpt_dir, 2).all_steps() == [6, 8]
    assert (tmp_path / "cut/exploration/network.json").exists()


def test_resume_refuses_a_changed_config(tmp_path):
    cfg = make_cfg(loop={"exploration_iters": 3})
    program.train(cfg, tmp_path, ("exploration",))
    with pytest.raises(InputError, match="sac.gamma changed"):
        program.train(
            make_cfg(loop={"exploration_iters": 3}, sac={"gamma": 0.5}),
            tmp_path,
            ("exploration",),
            resume=True,
        )


@pytest.mark.slow
def test_resume_after_kill_9(tmp_path):
    """A training process killed with SIGKILL resumes from its newest complete checkpoint."""
    cfg = make_cfg(loop={"exploration_iters": 100000, "checkpoint_every": 2})
    path = tmp_path / "cfg.yaml"
    path.write_text(yaml.safe_dump(config_to_dict(cfg)))
    run = tmp_path / "run"
    code = (
        "import sys, argparse; from jaxiil.agents import command; "
        "p = argparse.ArgumentParser(); command.add_arguments(p); "
        "sys.exit(command.run(p.parse_args(sys.argv[1:])))"
    )
    proc = subprocess.Popen(
        [sys.executable, "-c", code, "--config", str(path), "--out", str(run), "--no-progress"],
        cwd=REPO,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    ckpts = run / "exploration/checkpoints"
    try:
        deadline = time.time() + 240
        while time.time() < deadline:
            steps = (
                [int(p.name) for p in ckpts.glob("*") if p.name.isdigit()] if ckpts.exists() else []
            )
            if max(steps, default=0) >= 6:
                break
            time.sleep(0.05)
        else:
            pytest.fail("the training process wrote no checkpoint in time")
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
    latest = checkpoint.Checkpointer(ckpts, 2).latest_step()
    assert latest is not None and latest >= 6
    # continue a little past the newest checkpoint, and compare with an uninterrupted run
    longer = make_cfg(loop={"exploration_iters": latest + 3, "checkpoint_every": 2})
    resumed = program.train(longer, run, ("exploration",), resume=True)["exploration"]["state"]
    full = program.train(longer, tmp_path / "full", ("exploration",))["exploration"]["state"]
    _assert_same_state(full, resumed)


def test_same_seed_same_run_other_seed_other_run(tmp_path):
    runs = {}
    for name, seed in (("a", 0), ("b", 0), ("c", 1)):
        cfg = make_cfg(seed=seed, loop={"exploration_iters": 3})
        runs[name] = program.train(cfg, tmp_path / name, ("exploration",))["exploration"]["state"]
    _assert_same_state(runs["a"], runs["b"])
    a, c = (np.asarray(jax.tree.leaves(runs[k].learner.actor_params)[0]) for k in ("a", "c"))
    assert not np.array_equal(a, c)


# orbax leaves an asyncio callback behind a restore it refused; it fires on a closed loop
@pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")
def test_a_state_of_another_layout_is_refused_by_name_and_its_actor_still_loads(tmp_path):
    import jax.numpy as jnp

    saved = {"a": jnp.zeros(2), "b": jnp.ones((3, 2))}
    ckpt = checkpoint.Checkpointer(tmp_path / "checkpoints", 2)
    ckpt.save(1, saved, {"w": jnp.ones(4)})
    # the same layout comes back
    back = ckpt.restore(1, saved)
    assert float(back["b"].sum()) == 6.0
    # one more leaf (a state field added since), or a leaf of another shape: refused, named
    for like in ({**saved, "c": jnp.zeros(5)}, {"a": jnp.zeros(2), "b": jnp.ones((3, 4))}):
        with pytest.raises(InputError, match="another version of jaxiil"):
            ckpt.restore(1, like)
    ckpt.close()
    actor, step = checkpoint.restore_actor(tmp_path / "checkpoints")
    assert step == 1 and float(actor["w"].sum()) == 4.0


def test_a_state_with_empty_leaves_saves_and_restores(tmp_path):
    """Without a burn-in (`replay.burn_in: 0`) the collector's tail is an array of size 0,
    which orbax refuses to save: the checkpointer leaves empty leaves out and takes them back
    from the template, the others restored exactly."""
    import jax.numpy as jnp

    state = {
        "tail": jnp.zeros((4, 0, 3)),
        "h": jnp.arange(6.0).reshape(2, 3),
        "key": jax.random.key(7),
        "n": jnp.asarray(5, jnp.int32),
    }
    ckpt = checkpoint.Checkpointer(tmp_path / "ckpt", keep=2)
    ckpt.save(1, state, {"w": jnp.ones(2)})
    like = jax.tree.map(jnp.zeros_like, state)
    like["key"] = jax.random.key(0)
    restored = ckpt.restore(1, like)
    ckpt.close()
    _assert_same_state(state, restored)
    assert restored["tail"].shape == (4, 0, 3)


def test_average_of_the_last_checkpoints_is_the_mean_of_their_actors(tmp_path):
    """`average_actors` takes the kept checkpoints ending at `upto` and means each weight over
    them; one checkpoint comes back unchanged; too few kept, or a step not kept, is named."""
    import jax.numpy as jnp

    rng = np.random.default_rng(3)
    actors = {
        step: {"gru": {"w": rng.normal(size=(3, 2)).astype(np.float32)}, "b": rng.normal(size=4)}
        for step in (10, 20, 30, 40)
    }
    ckpt = checkpoint.Checkpointer(tmp_path / "ckpt", keep=3)  # 10 is dropped
    for step, actor in actors.items():
        ckpt.save(step, {"n": jnp.asarray(step)}, jax.tree.map(jnp.asarray, actor))
    ckpt.close()
    mean, steps = checkpoint.average_actors(tmp_path / "ckpt", 2, upto=30)
    assert steps == [20, 30]
    np.testing.assert_allclose(
        np.asarray(mean["gru"]["w"]), (actors[20]["gru"]["w"] + actors[30]["gru"]["w"]) / 2,
        rtol=1e-6,
    )  # fmt: skip
    assert mean["gru"]["w"].dtype == np.float32
    mean, steps = checkpoint.average_actors(tmp_path / "ckpt", 3)
    assert steps == [20, 30, 40]
    np.testing.assert_allclose(
        np.asarray(mean["b"]), np.mean([actors[s]["b"] for s in steps], axis=0), rtol=1e-6
    )
    alone, steps = checkpoint.average_actors(tmp_path / "ckpt", 1)
    assert steps == [40] and np.array_equal(np.asarray(alone["gru"]["w"]), actors[40]["gru"]["w"])
    with pytest.raises(InputError, match=r"only 2 kept \(20, 30\).*keep_checkpoints"):
        checkpoint.average_actors(tmp_path / "ckpt", 3, upto=30)
    with pytest.raises(InputError, match="no checkpoint 10; kept: 20, 30, 40"):
        checkpoint.average_actors(tmp_path / "ckpt", 1, upto=10)
    with pytest.raises(InputError, match="expected 1 or more"):
        checkpoint.average_actors(tmp_path / "ckpt", 0)
    with pytest.raises(InputError, match="no checkpoint directory"):
        checkpoint.average_actors(tmp_path / "absent", 2)
