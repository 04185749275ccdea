"""The actor's moving average (`sac.actor_average_decay`): that it is the exponential average of
the actor's iterates, that it leaves training alone, and that it is saved, restored, switched on
or off at a resume and read back by evaluation and export."""

from __future__ import annotations

import csv
import shutil

import jax
import numpy as np
import pytest

from jaxiil.agents import checkpoint, moving_average, program
from jaxiil.agents.envs import make_env
from jaxiil.agents.export import export_policy
from jaxiil.agents.train import compiled, init_state
from jaxiil.errors import InputError

from .conftest import make_cfg
from .test_checkpoint import _assert_same_state

DECAY = 0.8  # per update: with 4 updates an iteration keeps 0.8**4 = 0.41 of the old average


def _leaves(tree):
    return [np.asarray(x, np.float64) for x in jax.tree.leaves(tree)]


def test_the_average_follows_the_actor_by_the_exponential_average_of_its_iterates():
    """Iterating by hand: after each iteration the average is d**U times the one before plus
    (1 - d**U) times the actor the iteration left (U = 4 updates; U = 0 in the warm-up), the
    definition computed here in float64; the actor itself is the actor of a run without the
    average, bit for bit."""
    cfg = make_cfg(sac={"actor_average_decay": DECAY})
    plain = make_cfg()
    env = make_env(cfg.env.name, cfg.env.kwargs)
    ctx, fns = compiled(cfg, env, "exploration")
    ctx0, fns0 = compiled(plain, env, "exploration")
    state = init_state(ctx, jax.random.key(4))
    state0 = init_state(ctx0, jax.random.key(4))
    assert state0.actor_average is None
    want = _leaves(state.learner.actor_params)
    for a, w in zip(_leaves(state.actor_average), want, strict=True):
        np.testing.assert_array_equal(a, w)  # it starts at the initial actor
    keep = DECAY**cfg.loop.updates_per_iter
    for it in range(5):
        warm = it < cfg.loop.warmup_iters
        flags = (np.asarray(warm), np.asarray(not warm))
        state, _ = fns["iterate"](state, *flags)
        state0, _ = fns0["iterate"](state0, *flags)
        k = 1.0 if warm else keep
        want = [k * w + (1 - k) * a for w, a in zip(want, _leaves(state.learner.actor_params),
                                                      strict=True)]  # fmt: skip
        for got, w in zip(_leaves(state.actor_average), want, strict=True):
            np.testing.assert_allclose(got, w, rtol=1e-5, atol=1e-6)
        _assert_same_state(state.learner, state0.learner)
    # the average lags the actor: the two differ (the checks above are not of equal trees)
    actor, lagging = _leaves(state.learner.actor_params), _leaves(state.actor_average)
    moved = [np.abs(a - w).max() for a, w in zip(actor, lagging, strict=True)]
    assert max(moved) > 1e-4
    # the mean age of the averaged weights
    assert moving_average.horizon(0.999) == pytest.approx(1000.0)
    assert moving_average.horizon(0.0) == 1.0


def test_a_decay_outside_zero_to_one_is_refused():
    for bad in (1.0, -0.1):
        with pytest.raises(InputError, match=r"sac.actor_average_decay: must be in \[0, 1\)"):
            make_cfg(sac={"actor_average_decay": bad})


def _rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_the_average_is_saved_evaluated_switched_on_at_a_resume_and_exported(tmp_path):
    loop = {"checkpoint_every": 3, "keep_checkpoints": 3, "eval_every": 3}
    plain = make_cfg(loop=loop)
    averaged = make_cfg(loop=loop, sac={"actor_average_decay": DECAY})
    # a run without the average, and the same run with it: the same training
    off = program.train(plain, tmp_path / "off", ("exploration",))["exploration"]["state"]
    on = program.train(averaged, tmp_path / "on", ("exploration",))["exploration"]["state"]
    _assert_same_state(off.learner, on.learner)
    ckpts = tmp_path / "on/exploration/checkpoints"
    average, step = checkpoint.restore_actor(ckpts, moving=True)
    assert step == 6
    for a, b in zip(_leaves(average), _leaves(on.actor_average), strict=True):
        np.testing.assert_array_equal(a, b)
    # the evaluation rolls both out on the same envs: the columns are filled at its cadence
    rows = _rows(tmp_path / "on/exploration/metrics.csv")
    evaluated = [r for r in rows if r["eval_success"] != ""]
    assert [int(r["iteration"]) for r in evaluated] == [3, 6]
    assert all(r["eval_average_episodes"] != "" for r in evaluated)
    assert all(
        r["eval_average_success"] == "" for r in _rows(tmp_path / "off/exploration/metrics.csv")
    )
    # a checkpoint without an average has none to read
    with pytest.raises(InputError, match="holds no moving average of the actor"):
        checkpoint.restore_actor(tmp_path / "off/exploration/checkpoints", moving=True)

    # switched on at a resume from iteration 3: the average starts at that checkpoint's actor,
    # and one more iteration (iteration 4, four updates) moves it by the definition
    branch = tmp_path / "branch"
    shutil.copytree(tmp_path / "off", branch)
    shutil.rmtree(branch / "exploration/checkpoints/6")
    actor3, _ = checkpoint.restore_actor(branch / "exploration/checkpoints", 3)
    one_more = make_cfg(loop={**loop, "exploration_iters": 4}, sac={"actor_average_decay": DECAY})
    state = program.train(one_more, branch, ("exploration",), resume=True)["exploration"]["state"]
    keep = DECAY**4
    for got, a3, a4 in zip(_leaves(state.actor_average), _leaves(actor3),
                           _leaves(state.learner.actor_params), strict=True):  # fmt: skip
        np.testing.assert_allclose(got, keep * a3 + (1 - keep) * a4, rtol=1e-5, atol=1e-6)
    # and switched off again, the run resumes without it (and trains on as before)
    done = program.train(plain, branch, ("exploration",), resume=True)["exploration"]["state"]
    assert done.actor_average is None and int(done.iteration) == 6
    _assert_same_state(done.learner, off.learner)

    # export: the average in place of the actor, said so in the header's source
    from jaxiil.deploy.policy_format import read_policy_npz

    path = export_policy(tmp_path / "on", tmp_path / "avg.npz", "exploration", moving=True)
    header, arrays = read_policy_npz(path)
    assert header["source"]["moving_average"] is True
    plain_path = export_policy(tmp_path / "on", tmp_path / "actor.npz", "exploration")
    _, plain_arrays = read_policy_npz(plain_path)
    assert set(arrays) == set(plain_arrays)
    assert any(not np.array_equal(arrays[k], plain_arrays[k]) for k in arrays)
