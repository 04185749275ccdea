"""The critics' privileged view of the blind-grasp task: what the simulator knows and the IMUs
do not show.

Beyond the paper. The actor is blind: it sees the 36 IMU numbers and must infer the object's
place from how touching it bends the arm. Its critics are thrown away at deployment, so in
simulation they may see the true state (asymmetric actor-critic, Pinto et al. 2018,
"Asymmetric Actor Critic for Image-Based Robot Learning"): a value that knows where the object
stands relative to the base, whether it is rising and how much of the episode is left is far
easier to learn than one inferred from the observation history, and the actor's gradient
(Eq. 3) comes from that value. `network.critic_privileged: true` feeds these features to the
critics' Q heads (jaxiil.agents.networks); the actor and the exported policy never see them.

The env reports them in its info for the state before and after each step (`privileged`,
`next_privileged`): the Q of a transition is taken on the state its observation was made in,
and the Bellman target on the state after the step, before an auto-reset.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

# features, in this order (scales put each near unit size):
#   0-1 object minus base, x y, in 10 cm     2-3 base x y, in 10 cm
#   4   object rise above its rest height, in lift heights
#   5   touched yet (0 / 1)                   6   best enclosure so far, turns
#   7   fraction of the episode done          8   knocked over (0 / 1)
PRIVILEGED_SIZE = 9
_LENGTH_SCALE = 0.1  # m


def privileged_features(state, episode_steps: int, lift_height: jax.Array) -> jax.Array:
    """The features of one env's state (an arm EnvState), (PRIVILEGED_SIZE,) float32; 0 for
    what is not finite (the object of an env that blew up in this step: the step is truncated,
    and one NaN in a sampled batch would make the critics' gradient, so every weight, NaN)."""
    base_xy = state.base.position[:2]
    rise = state.obj.position[2] - state.obj.height0
    features = jnp.concatenate(
        [
            (state.obj.position[:2] - base_xy) / _LENGTH_SCALE,
            base_xy / _LENGTH_SCALE,
            jnp.stack(
                [
                    rise / lift_height,
                    state.encounter.astype(jnp.float32),
                    state.best_enclosure,
                    state.step.astype(jnp.float32) / episode_steps,
                    state.knocked.astype(jnp.float32),
                ]
            ),
        ]
    ).astype(jnp.float32)
    return jnp.where(jnp.isfinite(features), features, 0.0)
