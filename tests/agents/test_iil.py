from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxiil.agents import iil
from jaxiil.agents.config import IILConfig


@pytest.mark.parametrize(
    "schedule, progress, expected",
    [
        ("linear", 0.0, 1.0),
        ("linear", 0.5, 0.6),
        ("linear", 1.0, 0.2),
        ("linear", 3.0, 0.2),
        ("cosine", 0.0, 1.0),
        ("cosine", 0.5, 0.6),
        ("cosine", 1.0, 0.2),
        ("cosine", 0.25, 0.2 + 0.8 * (1 + np.cos(np.pi / 4)) / 2),
        ("constant", 0.7, 1.0),
    ],
)
def test_schedule_from_start_to_floor(schedule, progress, expected):
    cfg = IILConfig(schedule=schedule, start=1.0, floor=0.2, decay_updates=1000)
    assert float(iil.exploration_share(cfg, jnp.asarray(int(progress * 1000)))) == pytest.approx(
        expected, abs=1e-6
    )


def test_linear_share_decreases_monotonically():
    cfg = IILConfig(schedule="linear", start=0.9, floor=0.1, decay_updates=50)
    shares = [float(iil.exploration_share(cfg, jnp.asarray(u))) for u in range(0, 60, 5)]
    assert all(a >= b for a, b in zip(shares, shares[1:], strict=False))
    assert shares[0] == pytest.approx(0.9) and shares[-1] == pytest.approx(0.1)


def test_schedule_counted_in_env_steps_ignores_the_updates():
    cfg = IILConfig(schedule="linear", start=1.0, floor=0.2, decay_env_steps=4000)
    for env_steps, expected in [(0, 1.0), (1000, 0.8), (4000, 0.2), (9000, 0.2)]:
        for updates in (0, 10**6):  # the same share whatever the updates made
            share = iil.exploration_share(cfg, jnp.asarray(updates), jnp.asarray(env_steps))
            assert float(share) == pytest.approx(expected, abs=1e-6)
    with pytest.raises(ValueError, match="needs env_steps"):
        iil.exploration_share(cfg, jnp.asarray(0))


def test_default_length_is_100k_updates():
    share = iil.exploration_share(IILConfig(start=1.0, floor=0.0), jnp.asarray(25_000))
    assert float(share) == pytest.approx(0.75)


def _synthetic(n=20000):
    phase = jnp.concatenate([jnp.zeros(n, jnp.int32), jnp.ones(n, jnp.int32)])
    valid = jnp.ones(2 * n).at[::10].set(0.0)  # a tenth is padding
    return phase, valid


@pytest.mark.parametrize("share", [0.0, 0.3, 0.75, 1.0])
def test_masks_assign_synthetic_transitions_as_specified(share):
    phase, valid = _synthetic()
    m_exp, m_grasp = iil.assign(jax.random.key(0), phase, valid, jnp.asarray(share), True)
    m_exp, m_grasp, phase, valid = map(np.asarray, (m_exp, m_grasp, phase, valid))
    assert set(np.unique(m_exp)) <= {0.0, 1.0}
    np.testing.assert_array_equal(m_exp + m_grasp, valid)  # disjoint, and only valid ones
    assert m_exp[phase == 1].sum() == 0  # after the first contact: always the grasp objective
    np.testing.assert_array_equal(m_grasp[phase == 1], valid[phase == 1])
    pre = (phase == 0) & (valid == 1)
    frac = m_exp[pre].mean()
    sigma = np.sqrt(share * (1 - share) / pre.sum())
    assert abs(frac - share) <= 5 * sigma + 1e-9, (frac, share)


def test_assignment_depends_on_the_key_and_exploration_stage_is_all_sac():
    phase, valid = _synthetic(1000)
    a, _ = iil.assign(jax.random.key(1), phase, valid, jnp.asarray(0.5), True)
    b, _ = iil.assign(jax.random.key(2), phase, valid, jnp.asarray(0.5), True)
    assert not np.array_equal(a, b)
    m_exp, m_grasp = iil.assign(jax.random.key(1), phase, valid, jnp.asarray(1.0), False)
    assert float(m_exp.sum()) == 0.0
    np.testing.assert_array_equal(m_grasp, valid)
