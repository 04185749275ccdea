"""The grasp guide: a privileged teacher of the grasp phase in the iil stage's collection.

Beyond the paper. On the graspable design (experiments/configs/arm_graspable.yaml) the IIP of
session 5 found the object in 93 % of episodes but never closed the finger round it, and no
training episode ever lifted it: the grasp objective (Eq. 3) had no success to learn from.
The guide supplies some. In a fixed share of the training envs (the first `guide.envs * N`),
after an episode's first contact, a scripted grasp that reads the object's true position acts
instead of the IIP; before the contact the IIP searches there as everywhere. SAC is off-policy,
so those transitions train the critics like any other (the Bellman target uses the IIP's own
next action), and `losses.actor_loss` adds an imitation term on them: |pi_bar(h) - a_guide|^2 /
N_a, a behaviour-cloning regulariser in the manner of TD3+BC (Fujimoto & Gu 2021) and of
demonstrations in the replay (Vecerik et al. 2017). The IIP is blind, so it can only learn the
part of the teacher's grasp that its observation history predicts.

The guide never runs in evaluation, and the training metrics leave the guided envs out (their
successes are the teacher's).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import jax
import jax.numpy as jnp

from jaxiil.agents.config import GuideConfig
from jaxiil.errors import InputError


@dataclass(frozen=True, eq=False)
class Guide:
    """A teacher for the first `envs` of the training envs.

    Attributes:
      envs: how many envs (the first ones) it guides.
      teach: `(state) -> (action (act_dim,), active ())` for one env's state.
    """

    envs: int
    teach: Callable[[Any], tuple[jax.Array, jax.Array]]

    def apply(self, env_states: Any, actions: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
        """The actions the envs run and who chose them.

        Args:
          env_states: the envs' states before the step, leaves (N, ...).
          actions: (N, act_dim) the policy's actions.

        Returns:
          actions (N, act_dim); guided (N,) bool, true where the teacher chose this step's
          action; taught (N,) bool, the envs it guides (whatever the step).
        """
        n = actions.shape[0]
        taught = jnp.arange(n) < self.envs
        teacher, active = jax.vmap(self.teach)(env_states)
        guided = taught & active
        return jnp.where(guided[:, None], teacher.astype(actions.dtype), actions), guided, taught


def make_guide(cfg: GuideConfig, env: Any, num_envs: int) -> Guide | None:
    """The guide of a `guide` section for an env (None for policy "none" or no envs)."""
    envs = int(round(cfg.envs * num_envs))
    if cfg.policy == "none" or envs == 0:
        return None
    if cfg.policy == "finger_oracle":
        from jaxiil.arm import scripted  # the agents know no env: imported only when asked

        if not hasattr(env, "config") or not hasattr(env.config, "tendons"):
            raise InputError("guide.policy finger_oracle needs the blind_grasp env")
        return Guide(envs, scripted.contact_teacher(env, cfg.approach_steps))
    raise InputError(f"guide.policy: unknown {cfg.policy!r}")  # config.py lists the choices
