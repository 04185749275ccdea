"""The late learning-rate decay (`sac.lr_decay`): its closed form, that scaling Adam's update is
scaling its rate, and that a run branched off at a checkpoint into the decay is (to rounding)
the run that had the decay from the start."""

from __future__ import annotations

import json
import math
import shutil

import jax
import numpy as np
import pytest

from jaxiil.agents import lr_schedule, program
from jaxiil.agents.config import SACConfig
from jaxiil.agents.envs import make_env
from jaxiil.agents.train import init_state, iterate, make_context
from jaxiil.errors import InputError

from .conftest import make_cfg
from .test_checkpoint import _assert_same_state, _csv


@pytest.mark.parametrize("shape", ["linear", "cosine"])
def test_the_scale_is_one_until_the_start_then_falls_to_the_final_scale(shape):
    sac = SACConfig(lr_decay=shape, lr_decay_start=1000, lr_decay_env_steps=400, lr_final_scale=0.2)
    scale = lambda e: float(lr_schedule.learning_rate_scale(sac, e))  # noqa: E731
    assert scale(0) == scale(1000) == 1.0
    # half-way both shapes are at the mean of 1 and the final scale; a quarter of the way the
    # linear fall has done a quarter, the cosine (1 - cos(pi/4)) / 2 of it
    assert scale(1200) == pytest.approx(0.6, abs=1e-6)
    done = 0.25 if shape == "linear" else (1 - math.cos(math.pi / 4)) / 2
    assert scale(1100) == pytest.approx(1 - 0.8 * done, abs=1e-6)
    assert scale(1400) == pytest.approx(0.2, abs=1e-6) and scale(10**7) == pytest.approx(0.2)
    values = [scale(e) for e in range(900, 1500, 20)]
    assert all(a >= b for a, b in zip(values, values[1:], strict=False))
    assert float(lr_schedule.learning_rate_scale(SACConfig(), 10**7)) == 1.0


@pytest.mark.parametrize("shape", ["linear", "cosine"])
def test_the_rate_decay_and_the_exploration_share_draw_the_same_curve(shape):
    """`sac.lr_decay` and `iil.schedule` of one shape, from 1 to 0.2 over the same env steps,
    are the same function of the progress (jaxiil.agents.anneal), from their first step."""
    from jaxiil.agents import iil
    from jaxiil.agents.config import IILConfig

    sac = SACConfig(lr_decay=shape, lr_decay_start=0, lr_decay_env_steps=640, lr_final_scale=0.2)
    share = IILConfig(schedule=shape, start=1.0, floor=0.2, decay_env_steps=640)
    for e in (0, 64, 160, 320, 577, 640, 900):
        lr = float(lr_schedule.learning_rate_scale(sac, e))
        assert lr == float(iil.exploration_share(share, 0, e)), e
    with pytest.raises(ValueError, match="unknown sac.lr_decay"):
        lr_schedule.learning_rate_scale(SACConfig(lr_decay="step", lr_decay_env_steps=1), 0)


def test_a_decay_is_refused_without_its_length_and_a_final_scale_outside_0_1():
    with pytest.raises(InputError, match="sac.lr_decay_env_steps .* is required"):
        make_cfg(sac={"lr_decay": "cosine"})
    with pytest.raises(InputError, match=r"sac.lr_final_scale: must be in \[0, 1\]"):
        make_cfg(sac={"lr_decay": "cosine", "lr_decay_env_steps": 10, "lr_final_scale": 1.5})


def test_scaling_the_update_is_training_at_the_scaled_rate():
    """One iteration (collection, 4 updates) with the decay a quarter of its way equals one at
    a constant 1 - 0.6/4 of the rate: Adam's update is linear in the rate."""
    env_steps = 16 * 8  # one iteration's collection: every update of the first sees this many
    decayed = make_cfg(
        sac={"lr_decay": "linear", "lr_decay_env_steps": 4 * env_steps, "lr_final_scale": 0.4}
    )
    g = float(lr_schedule.learning_rate_scale(decayed.sac, env_steps))
    assert g == pytest.approx(1 - 0.6 / 4, abs=1e-6)
    scaled = make_cfg(sac={"actor_lr": 1e-3 * g, "critic_lr": 1e-3 * g})
    full = make_cfg()
    env = make_env(full.env.name, full.env.kwargs)
    learned = {}
    for name, cfg in (("decayed", decayed), ("scaled", scaled), ("full", full)):
        ctx = make_context(cfg, env, "exploration")
        state = init_state(ctx, jax.random.key(3))
        state, _ = jax.jit(lambda s, ctx=ctx: iterate(ctx, s, np.asarray(False), np.asarray(True)))(
            state
        )
        assert int(state.env_steps) == env_steps
        learned[name] = (state.learner.actor_params, state.learner.critic_params)
    pairs = zip(
        jax.tree.leaves(learned["decayed"]), jax.tree.leaves(learned["scaled"]), strict=True
    )
    for a, b in pairs:
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-5, atol=1e-7)
    start = jax.tree.leaves(init_state(ctx, jax.random.key(3)).learner.actor_params)
    # the full rate moved the actor further than the decayed one did
    moved = lambda n: sum(  # noqa: E731
        float(np.abs(np.asarray(x) - np.asarray(s)).sum())
        for x, s in zip(jax.tree.leaves(learned[n][0]), start, strict=True)
    )
    assert moved("decayed") < 0.95 * moved("full")


def test_a_run_branched_off_into_the_decay_is_the_run_decayed_from_the_start(tmp_path):
    loop = {"exploration_iters": 6, "checkpoint_every": 3, "keep_checkpoints": 3}
    per_iter = 16 * 8
    constant = make_cfg(loop=loop)
    decay = {"lr_decay": "cosine", "lr_decay_start": 3 * per_iter, "lr_decay_env_steps": per_iter}
    decayed = make_cfg(loop=loop, sac=decay)

    from_start = program.train(decayed, tmp_path / "decayed", ("exploration",))
    program.train(constant, tmp_path / "constant", ("exploration",))
    # the branch: a copy of the constant run without its checkpoints after iteration 3
    branch = tmp_path / "branch"
    shutil.copytree(tmp_path / "constant", branch)
    shutil.rmtree(branch / "exploration/checkpoints/6")
    branched = program.train(decayed, branch, ("exploration",), resume=True)

    # the same run up to rounding: its first three iterations ran in the constant program,
    # whose compiled arithmetic (XLA's fusions) may round a last bit apart from the decay's
    _assert_same_state(
        from_start["exploration"]["state"], branched["exploration"]["state"], 1e-5, 1e-6
    )
    rows = [_csv(d / "exploration/metrics.csv") for d in (tmp_path / "decayed", branch)]
    assert [r.keys() for r in rows[0]] == [r.keys() for r in rows[1]] and len(rows[0]) == 6
    for r0, r1 in zip(*rows, strict=True):
        for k in r0:
            x, y = (float(v) if v else math.nan for v in (r0[k], r1[k]))
            assert x == pytest.approx(y, rel=1e-4, abs=1e-6, nan_ok=True), k
    assert json.loads((branch / "config.json").read_text())["sac"]["lr_decay"] == "cosine"
    # the decay changed the run: its actor is not the constant run's
    const_actor = jax.tree.leaves(
        program.train(constant, tmp_path / "constant", ("exploration",), resume=True)[
            "exploration"
        ]["state"].learner.actor_params
    )
    branch_actor = jax.tree.leaves(branched["exploration"]["state"].learner.actor_params)
    assert any(not np.array_equal(a, b) for a, b in zip(const_actor, branch_actor, strict=True))

    # past the start the decay keys are fixed, both ways
    with pytest.raises(InputError, match=r"sac\.lr_decay, sac\.lr_decay_env_steps.* changed"):
        program.train(constant, branch, ("exploration",), resume=True)
    with pytest.raises(InputError, match=r"sac\.lr_decay, sac\.lr_decay_env_steps.* changed"):
        program.train(decayed, tmp_path / "constant", ("exploration",), resume=True)
    # a start moved back before a checkpoint taken at the full rates is refused too
    shutil.rmtree(branch / "exploration/checkpoints/6")
    earlier = make_cfg(loop=loop, sac={**decay, "lr_decay_start": 2 * per_iter})
    with pytest.raises(InputError, match=r"sac\.lr_decay_start changed"):
        program.train(earlier, branch, ("exploration",), resume=True)
    assert program.resume_changes("sac.lr_final_scale", {"exploration"}, before_decay=True)
    assert not program.resume_changes("sac.lr_final_scale", {"exploration"})
    assert not program.resume_changes("sac.actor_lr", {"exploration"}, before_decay=True)
