"""The reward terms, one at a time, against the documented formulas."""

from __future__ import annotations

import jax.numpy as jnp
import pytest

from jaxiil.arm import rewards
from jaxiil.arm.config import RewardConfig

W = rewards.weights_from_config(RewardConfig())
N = 20


def _grasp(now=(), prev=(), force=None, gain=0.0, knocked=False, success=False):
    c_now = jnp.zeros(N, bool).at[jnp.asarray(now, int)].set(True) if now else jnp.zeros(N, bool)
    c_prev = jnp.zeros(N, bool).at[jnp.asarray(prev, int)].set(True) if prev else jnp.zeros(N, bool)
    f = jnp.zeros(N) if force is None else jnp.asarray(force)
    return float(
        rewards.grasp(W, c_now, c_prev, f, gain, jnp.asarray(knocked), jnp.asarray(success))
    )


def test_exploration_rewards_new_cells_and_penalises_tip_oscillation():
    assert float(rewards.exploration(W, 3, 0.0)) == pytest.approx(3 * W.new_cell)
    assert float(rewards.exploration(W, 0, 0.2)) == pytest.approx(-0.2 * float(W.tip_oscillation))


def test_the_exploration_knock_over_penalty_is_off_by_default_and_costs_its_weight():
    # the paper's exploration reward does not see the object: by default toppling it is free
    assert float(rewards.exploration(W, 2, 0.0, jnp.asarray(True))) == pytest.approx(2.0)
    careful = rewards.weights_from_config(RewardConfig(exploration_knock_over=20.0))
    assert float(rewards.exploration(careful, 2, 0.0, jnp.asarray(True))) == pytest.approx(-18.0)
    assert float(rewards.exploration(careful, 2, 0.0, jnp.asarray(False))) == pytest.approx(2.0)


def test_the_exploration_encounter_bonus_is_off_by_default_and_pays_its_weight():
    assert float(rewards.exploration(W, 2, 0.0, False, jnp.asarray(True))) == pytest.approx(2.0)
    pressing = rewards.weights_from_config(RewardConfig(exploration_encounter=4.0))
    assert float(rewards.exploration(pressing, 2, 0.0, False, jnp.asarray(True))) == 6.0
    assert float(rewards.exploration(pressing, 2, 0.0, False, jnp.asarray(False))) == 2.0


def test_grasp_terms():
    assert _grasp() == 0.0
    # stable contact: only elements touching now and a step ago, as a share of the arm
    assert _grasp(now=(3, 4, 5, 6), prev=(4, 5)) == pytest.approx(float(W.contact) * 2 / N)
    assert _grasp(gain=0.25) == pytest.approx(0.25 * float(W.enclosure))
    force = jnp.zeros(N).at[2].set(float(W.force_limit) + 2.0).at[3].set(1.0)
    assert _grasp(now=(2, 3), prev=(2, 3), force=force) == pytest.approx(
        float(W.contact) * 2 / N - 2.0 * float(W.force)
    )
    assert _grasp(knocked=True) == pytest.approx(-float(W.knock_over))
    assert _grasp(prev=(7,)) == pytest.approx(-float(W.contact_loss))  # all contact lost
    assert _grasp(now=(8,), prev=(7,)) == 0.0  # contact moved, not lost, not stable
    assert _grasp(success=True) == pytest.approx(float(W.success))


def test_the_env_charges_the_search_for_an_object_it_topples():
    """An object laid on its side at reset falls over in the first step: with the weight set,
    that step's exploration reward is lower by exactly the weight, and nothing else changes."""
    import jax

    from jaxiil.arm.register import blind_grasp

    def first_step(weight):
        env = blind_grasp(arm={"n_elem": 6}, rewards={"exploration_knock_over": weight})
        key = jax.random.PRNGKey(4)
        _, state = env.reset(key, env.default_params)
        side = jnp.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])  # 90 deg about x
        state = state.replace(obj=state.obj.replace(rotation=side @ state.obj.rotation))
        action = jnp.array([-1.0, -1.0, 0.0, 0.0])
        *_, info = env.step(key, state, action, env.default_params)
        return info

    paper, careful = first_step(0.0), first_step(7.0)
    assert bool(paper["knocked_over"]) and bool(careful["knocked_over"])
    assert float(careful["reward_exploration"]) == pytest.approx(
        float(paper["reward_exploration"]) - 7.0, abs=1e-5
    )
    assert float(careful["reward_grasp"]) == pytest.approx(float(paper["reward_grasp"]))
