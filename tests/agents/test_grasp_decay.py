"""The late fall of the grasp term's weight (`iil.grasp_decay`): its closed form, that an update
at a point of the fall is the update at that constant weight, and that a run branched off at a
checkpoint into the fall is (to rounding) the run that had it from the start."""

from __future__ import annotations

import math
import shutil

import jax
import numpy as np
import pytest

from jaxiil.agents import iil, lr_schedule, program
from jaxiil.agents.config import IILConfig, SACConfig
from jaxiil.agents.envs import make_env
from jaxiil.agents.train import init_state, make_context, sgd_step
from jaxiil.errors import InputError

from .conftest import make_cfg
from .test_checkpoint import _assert_same_state, _csv
from .test_losses import _random_batch


@pytest.mark.parametrize("shape", ["linear", "cosine"])
def test_the_weight_holds_until_the_start_then_falls_to_the_final_weight(shape):
    cfg = IILConfig(
        grasp_weight=0.5,
        grasp_decay=shape,
        grasp_decay_start=1000,
        grasp_decay_env_steps=400,
        grasp_final_weight=0.1,
    )
    weight = lambda e: float(iil.grasp_weight(cfg, e))  # noqa: E731
    assert weight(0) == weight(1000) == 0.5
    # half-way both shapes are at the mean of the two weights; a quarter of the way the linear
    # fall has done a quarter of it, the cosine (1 - cos(pi/4)) / 2
    assert weight(1200) == pytest.approx(0.3, abs=1e-6)
    done = 0.25 if shape == "linear" else (1 - math.cos(math.pi / 4)) / 2
    assert weight(1100) == pytest.approx(0.5 - 0.4 * done, abs=1e-6)
    assert weight(1400) == pytest.approx(0.1, abs=1e-6) and weight(10**7) == pytest.approx(0.1)
    values = [weight(e) for e in range(900, 1500, 20)]
    assert all(a >= b for a, b in zip(values, values[1:], strict=False))
    # the learning rates' decay of the same shape, start and length draws the same curve,
    # scaled: one anneal for both (jaxiil.agents.anneal)
    sac = SACConfig(lr_decay=shape, lr_decay_start=1000, lr_decay_env_steps=400, lr_final_scale=0.2)
    for e in (0, 1000, 1064, 1200, 1333, 1400, 5000):
        assert weight(e) == pytest.approx(0.5 * float(lr_schedule.learning_rate_scale(sac, e)))
    # without a fall the weight is the constant, whatever the step
    assert float(iil.grasp_weight(IILConfig(grasp_weight=0.05), 10**7)) == pytest.approx(0.05)
    # the temperature's factor follows the weight over the configured one, at most 1
    for e in (0, 1100, 1200, 1400):
        assert float(iil.temperature_scale(cfg, e)) == pytest.approx(weight(e) / 0.5)
    rising = IILConfig(grasp_weight=0.0, grasp_decay=shape, grasp_decay_env_steps=10,
                       grasp_final_weight=2.0)  # fmt: skip
    assert float(iil.temperature_scale(rising, 0)) == 0.0  # a weight of 0: it stands
    assert (
        float(iil.temperature_scale(rising, 5)) == 1.0 == float(iil.temperature_scale(rising, 99))
    )
    assert float(iil.temperature_scale(IILConfig(grasp_weight=0.05), None)) == 1.0


def test_a_fall_is_refused_without_its_length_a_negative_weight_or_its_env_steps():
    with pytest.raises(InputError, match=r"iil.grasp_decay_env_steps .* is required"):
        make_cfg(iil={"grasp_decay": "linear"})
    with pytest.raises(InputError, match=r"iil.grasp_final_weight: must be >= 0"):
        make_cfg(
            iil={"grasp_decay": "linear", "grasp_decay_env_steps": 8, "grasp_final_weight": -1}
        )
    with pytest.raises(InputError, match=r"iil.grasp_decay"):
        make_cfg(iil={"grasp_decay": "step", "grasp_decay_env_steps": 8})
    with pytest.raises(ValueError, match="needs env_steps"):
        iil.grasp_weight(IILConfig(grasp_decay="cosine", grasp_decay_env_steps=8))


def test_an_update_during_the_fall_is_the_update_at_that_constant_weight():
    """sgd_step of the iil stage at a point of the fall moves the actor as a config with the
    weight there, held constant, does; past the fall's end with a final weight of 0 the SAC
    term leaves the actor alone, as a constant weight of 0 does. The temperature's step is
    scaled with the weight, so it stops with the term (iil.temperature_scale)."""
    fade = {"grasp_decay": "linear", "grasp_decay_start": 1000, "grasp_decay_env_steps": 400}
    faded = make_cfg(iil={**fade, "grasp_weight": 1.0, "grasp_final_weight": 0.0})
    env = make_env(faded.env.name, faded.env.kwargs)

    def updates(cfg, *env_steps):
        ctx = make_context(cfg, env, "iil")
        reference = ctx.nets.init_actor(jax.random.key(11))  # any frozen actor will do
        state = init_state(ctx, jax.random.key(3), reference)
        batch = _random_batch(ctx.nets, cfg, jax.random.key(5), b=cfg.sac.batch_size)
        run = jax.jit(lambda e: sgd_step(ctx, state.learner, state.reference_params, batch,
                                         jax.random.key(7), None, e))  # fmt: skip
        out = [run(np.int32(e)) for e in env_steps]
        # the temperature's step: log(alpha) after the update minus before
        return [
            (jax.tree.leaves(learner.actor_params), m | {"dlog_alpha": float(
                learner.log_alpha - state.learner.log_alpha
            )})
            for learner, m in out
        ]  # fmt: skip

    def same(a, b):
        return all(np.allclose(x, y, rtol=1e-5, atol=1e-7) for x, y in zip(a, b, strict=True))

    # a quarter of the way (weight 0.75), and past the end (weight 0)
    (mid, m_mid), (past, m_past) = updates(faded, 1100, 5000)
    assert float(m_mid["grasp_weight"]) == pytest.approx(0.75)
    assert float(m_past["grasp_weight"]) == 0.0
    [(at_075, m_075)] = updates(make_cfg(iil={"grasp_weight": 0.75}), 1100)
    [(without, m_without)] = updates(make_cfg(iil={"grasp_weight": 0.0}), 5000)
    assert "grasp_weight" not in m_075  # logged with a fall only
    assert same(mid, at_075) and same(past, without)
    assert not same(mid, past)  # the weight is felt: the SAC term moves the actor at 0.75
    # the temperature slows with the term (its Adam step times 0.75) and stops without it
    assert m_075["dlog_alpha"] != 0.0
    # (to the float32 spacing of log(alpha) near log(0.1), about 2.4e-7)
    assert m_mid["dlog_alpha"] == pytest.approx(0.75 * m_075["dlog_alpha"], abs=1e-6)
    assert m_past["dlog_alpha"] == 0.0 and m_without["dlog_alpha"] == 0.0


def test_a_run_branched_off_into_the_fall_is_the_run_faded_from_the_start(tmp_path):
    loop = {"checkpoint_every": 3, "keep_checkpoints": 2}
    per_iter = 16 * 8
    fade = {
        "grasp_decay": "cosine",
        "grasp_decay_start": 3 * per_iter,
        "grasp_decay_env_steps": 2 * per_iter,
    }
    constant = make_cfg(loop=loop)
    faded = make_cfg(loop=loop, iil=fade)

    from_start = program.train(faded, tmp_path / "faded")
    program.train(constant, tmp_path / "constant")
    # the branch: a copy of the constant run without its iil checkpoint after iteration 3
    branch = tmp_path / "branch"
    shutil.copytree(tmp_path / "constant", branch)
    shutil.rmtree(branch / "iil/checkpoints/6")
    branched = program.train(faded, branch, ("iil",), resume=True)

    _assert_same_state(from_start["iil"]["state"], branched["iil"]["state"], 1e-5, 1e-6)
    # the CSV logs the weight in force, the closed form at each update's env steps: every
    # update of an iteration sees the env steps collected by the end of its collection
    # (the warm-up's iterations make no update, and the branch's first three come from the
    # constant run, which logs no weight)
    rows = _csv(tmp_path / "faded/iil/metrics.csv")
    updating = [r for r in rows if int(r["updates"]) > 0 and int(r["iteration"]) > 2]
    assert [int(r["iteration"]) for r in updating] == [3, 4, 5, 6]
    for r in updating:
        want = float(iil.grasp_weight(faded.iil, int(r["env_steps"])))
        assert float(r["grasp_weight"]) == pytest.approx(want, abs=1e-5), r["iteration"]
    assert float(updating[-1]["grasp_weight"]) < 0.2 < float(updating[1]["grasp_weight"]) < 1.0
    assert all(r["grasp_weight"] == "" for r in rows[:2])
    branch_rows = _csv(branch / "iil/metrics.csv")
    assert [r["grasp_weight"] for r in branch_rows[3:]] == [r["grasp_weight"] for r in rows[3:]]
    # the fall changed the run: its actor is not the constant run's
    const_actor = jax.tree.leaves(
        program.train(constant, tmp_path / "constant", ("iil",), resume=True)["iil"][
            "state"
        ].learner.actor_params
    )
    branch_actor = jax.tree.leaves(branched["iil"]["state"].learner.actor_params)
    assert any(not np.array_equal(x, y) for x, y in zip(const_actor, branch_actor, strict=True))

    # past the start the fall's keys are fixed, both ways
    with pytest.raises(InputError, match=r"iil\.grasp_decay, iil\.grasp_decay_env_steps.* changed"):
        program.train(constant, branch, ("iil",), resume=True)
    with pytest.raises(InputError, match=r"iil\.grasp_decay, iil\.grasp_decay_env_steps.* changed"):
        program.train(faded, tmp_path / "constant", ("iil",), resume=True)
    # a start moved back before a checkpoint taken at the full weight is refused too
    shutil.rmtree(branch / "iil/checkpoints/6")
    earlier = make_cfg(loop=loop, iil={**fade, "grasp_decay_start": 2 * per_iter})
    with pytest.raises(InputError, match=r"iil\.grasp_decay_start changed"):
        program.train(earlier, branch, ("iil",), resume=True)
    assert program.resume_changes("iil.grasp_final_weight", {"iil"}, before_grasp_decay=True)
    assert not program.resume_changes("iil.grasp_final_weight", {"iil"})
    assert not program.resume_changes("iil.grasp_final_weight", {"iil"}, before_decay=True)
    assert not program.resume_changes("iil.grasp_weight", {"iil"}, before_grasp_decay=True)
