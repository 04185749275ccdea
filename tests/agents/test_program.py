"""The training program's stages: what a resume may change, completed stages left alone, and
the SAC ablations trained without an exploration reference."""

from __future__ import annotations

import json
import math
from functools import partial

import jax
import numpy as np
import pytest

from jaxiil.agents import program
from jaxiil.agents.envs import make_env
from jaxiil.agents.train import compiled, init_state, iterate, make_context
from jaxiil.errors import InputError

from .conftest import make_cfg
from .test_checkpoint import _assert_same_state, _csv


def test_resume_may_change_the_iil_section_until_the_iil_stage_starts(tmp_path):
    loop = {"exploration_iters": 3, "iil_iters": 3}
    cfg = make_cfg(loop=loop)  # iil.decay_updates 16, grasp weight 1
    other = make_cfg(loop=loop, iil={"decay_updates": 1000, "grasp_weight": 0.5})
    # the exploration stage reads no key of the iil section: its traced program is the same
    env = make_env(cfg.env.name, cfg.env.kwargs)
    traced = []
    for c in (cfg, other):
        ctx = make_context(c, env, "exploration")
        state = jax.eval_shape(lambda ctx=ctx: init_state(ctx, jax.random.key(0)))
        flags = (np.asarray(False), np.asarray(True))
        traced.append(str(jax.make_jaxpr(partial(iterate, ctx))(state, *flags)))
    assert traced[0] == traced[1]
    assert compiled(other, env, "exploration")[1] is compiled(cfg, env, "exploration")[1]

    # so a run whose iil stage has not started may change it (before: refused) ...
    run = tmp_path / "run"
    program.train(cfg, run, ("exploration",))
    program.train(other, run, resume=True)
    assert json.loads((run / "config.json").read_text())["iil"]["decay_updates"] == 1000
    # ... and once the iil stage holds a checkpoint, may not
    with pytest.raises(InputError, match=r"iil\.decay_updates, iil\.grasp_weight changed"):
        program.train(cfg, run, resume=True)
    longer = make_cfg(
        loop={**loop, "exploration_iters": 4}, iil={"decay_updates": 1000, "grasp_weight": 0.5}
    )
    with pytest.raises(InputError, match=r"loop\.exploration_iters changed"):
        program.train(longer, run, resume=True)
    assert program.resume_changes("loop.iil_iters", {"exploration", "iil"})
    assert program.resume_changes("sac.gamma", set())
    assert not program.resume_changes("seed", {"exploration"})
    # the grasp guide teaches the iil stage only: like the iil section
    assert program.resume_changes("guide.envs", {"exploration"})
    assert not program.resume_changes("guide.envs", {"exploration", "iil"})


class _Spy:
    """Records the calls of a stage's compiled functions (by stage and name)."""

    def __init__(self, monkeypatch):
        self.calls: list[tuple[str, str]] = []
        real = program.compiled

        def spied(cfg, env, stage):
            ctx, fns = real(cfg, env, stage)
            return ctx, {name: self._wrap(stage, name, fn) for name, fn in fns.items()}

        monkeypatch.setattr(program, "compiled", spied)

    def _wrap(self, stage, name, fn):
        def call(*args):
            self.calls.append((stage, name))
            return fn(*args)

        return call


def test_resuming_a_completed_stage_runs_nothing_of_it_again(tmp_path, monkeypatch):
    cfg = make_cfg(loop={"exploration_iters": 3, "iil_iters": 3, "eval_every": 2})
    run = tmp_path / "run"
    done = program.train(cfg, run, ("exploration",))["exploration"]
    stage = run / "exploration"
    spy = _Spy(monkeypatch)

    # killed after its last checkpoint, before complete.json: the logged evaluation is reused
    (stage / "complete.json").unlink()
    again = program.train(cfg, run, ("exploration",), resume=True)["exploration"]["final_eval"]
    assert spy.calls == []  # before: the final evaluation, again
    assert again.keys() == done["final_eval"].keys()
    for k, v in done["final_eval"].items():
        assert (math.isnan(v) and math.isnan(again[k])) or again[k] == pytest.approx(v, rel=1e-5)

    # asked for one more iteration (allowed: the iil stage has not started), it runs just that
    cfg = make_cfg(loop={"exploration_iters": 4, "iil_iters": 3, "eval_every": 2})
    done = program.train(cfg, run, ("exploration",), resume=True)["exploration"]
    assert spy.calls == [("exploration", "iterate"), ("exploration", "evaluate")]
    assert json.loads((stage / "complete.json").read_text())["iterations"] == 4
    assert [int(r["iteration"]) for r in _csv(stage / "metrics.csv")] == [1, 2, 3, 4]

    # complete: resuming the run trains the iil stage and leaves the exploration stage alone
    files = {name: (stage / name).read_bytes() for name in ("metrics.csv", "complete.json")}
    plotted = (stage / "curves.png").stat().st_mtime_ns
    spy.calls.clear()
    res = program.train(cfg, run, resume=True)
    assert [c for c in spy.calls if c[0] == "exploration"] == []  # before: its final eval again
    assert ("iil", "iterate") in spy.calls
    assert {name: (stage / name).read_bytes() for name in files} == files
    assert (stage / "curves.png").stat().st_mtime_ns == plotted
    assert res["exploration"]["final_eval"] == done["final_eval"]
    _assert_same_state(res["exploration"]["state"], done["state"])


def test_a_config_without_reference_trains_the_iil_stage_alone(tmp_path):
    """The SAC ablations (no transition to Eq. 2): no exploration stage by default, and the iil
    stage does not run the reference at all (a NaN one would poison a masked-out term)."""
    cfg = make_cfg(
        iil={"schedule": "constant", "start": 0.0, "floor": 0.0},
        loop={"exploration_iters": 3, "iil_iters": 3},
    )
    assert not cfg.uses_reference and cfg.stages == ("iil",)
    assert make_cfg().stages == ("exploration", "iil")
    assert make_cfg(iil={"start": 0.0, "floor": 0.0, "init_from_reference": True}).uses_reference
    assert not make_cfg(iil={"exploration_weight": 0.0}).uses_reference
    res = program.train(cfg, tmp_path / "run")
    assert list(res) == ["iil"] and not (tmp_path / "run/exploration").exists()
    assert (tmp_path / "run/iil/complete.json").exists()

    env = make_env(cfg.env.name, cfg.env.kwargs)
    ctx, _ = compiled(cfg, env, "iil")
    nan_reference = jax.tree.map(lambda x: x * np.nan, ctx.nets.init_actor(jax.random.key(1)))
    out = program.run_stage(cfg, env, "iil", tmp_path / "nan", False, nan_reference, False)
    rows = _csv(tmp_path / "nan/metrics.csv")
    assert all(math.isfinite(float(r["actor_loss"])) for r in rows if r["actor_loss"])
    assert all(np.isfinite(x).all() for x in jax.tree.leaves(out["state"].learner.actor_params))


def _env_like(obs_dim: int, phase_oracle: bool):
    """What exploration_reference reads of an env: its observation size and sensor options."""
    from types import SimpleNamespace

    sensors = SimpleNamespace(phase_oracle=phase_oracle)
    return SimpleNamespace(observation_size=obs_dim, config=SimpleNamespace(sensors=sensors))


def test_a_blind_reference_serves_an_iil_stage_that_reads_the_phase(tmp_path):
    """A reference trained on the env's observations is widened for one more, the phase
    oracle's (zero weight on it); any other mismatch is refused, naming both sizes."""
    cfg = make_cfg(loop={"exploration_iters": 3})
    run = tmp_path / "run"
    program.train(cfg, run, ("exploration",))
    env = make_env(cfg.env.name, cfg.env.kwargs)
    obs_dim = int(env.observation_size)
    params = program.exploration_reference(run, env)
    same = program.exploration_reference(run, _env_like(obs_dim, phase_oracle=False))
    jax.tree.map(np.testing.assert_array_equal, params, same)
    wide = program.exploration_reference(run, _env_like(obs_dim + 1, phase_oracle=True))
    w, w_wide = params["params"]["gru0"]["w_x"], wide["params"]["gru0"]["w_x"]
    assert w_wide.shape == (w.shape[0] + 1, w.shape[1])
    np.testing.assert_array_equal(w_wide[obs_dim], 0.0)  # the phase's row
    np.testing.assert_array_equal(np.delete(np.asarray(w_wide), obs_dim, axis=0), w)
    with pytest.raises(InputError, match=rf"reads {obs_dim} .* gives {obs_dim + 1}"):
        program.exploration_reference(run, _env_like(obs_dim + 1, phase_oracle=False))
    with pytest.raises(InputError, match=rf"reads {obs_dim} .* gives {obs_dim + 2}"):
        program.exploration_reference(run, _env_like(obs_dim + 2, phase_oracle=True))
