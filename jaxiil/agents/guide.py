"""The grasp guide: a privileged teacher of the grasp phase in the iil stage's collection.

Beyond the paper. On the graspable design (experiments/configs/arm_graspable.yaml) the IIP of
session 5 found the object in 93 % of episodes but never closed the finger round it, and no
training episode ever lifted it: the grasp objective (Eq. 3) had no success to learn from.
The guide supplies some. In a fixed share of the training envs (the first `guide.envs * N`),
after an episode's first contact, a scripted grasp that reads the object's true position acts
instead of the IIP; before the contact the IIP searches there as everywhere. SAC is off-policy,
so those transitions train the critics like any other (the Bellman target uses the IIP's own
next action), and `losses.actor_loss` adds an imitation term |pi_bar(h) - a_teacher|^2 / N_a, a
behaviour-cloning regulariser in the manner of TD3+BC (Fujimoto & Gu 2021) and of
demonstrations in the replay (Vecerik et al. 2017). With `guide.imitate: guided` it applies on
the steps the teacher chose; with `all`, also on the IIP's own steps after a contact in every
env, labelled with what the teacher would have done there (DAgger's relabelling, Ross et al.
2011; a privileged teacher as in Chen et al. 2019, "Learning by Cheating"), so that the IIP
also learns to recover from the states its own mistakes lead to. The IIP is blind, so it can
only learn the part of the teacher's grasp that its observation history predicts.

The guide never runs in evaluation, and the training metrics leave the guided envs out (their
successes are the teacher's).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import jax
import jax.numpy as jnp
from flax import struct

from jaxiil.agents.config import TWO_TOUCH_TEACHERS, GuideConfig
from jaxiil.errors import InputError


@struct.dataclass
class GuidedStep:
    """One control step of N envs under a guide.

    Attributes:
      actions: (N, act_dim) what the envs run.
      guided: (N,) bool, true where the teacher chose this step's action.
      taught: (N,) bool, the envs the guide teaches (whatever the step).
      teacher_action: (N, act_dim) the teacher's action in every env (a label where the
        policy acted: DAgger's relabelling, `guide.imitate: all`).
      teacher_active: (N,) bool, where the teacher has an action (after the contact).
      memory: the teacher's memory after the step, leaves (N, ...).
    """

    actions: jax.Array
    guided: jax.Array
    taught: jax.Array
    teacher_action: jax.Array
    teacher_active: jax.Array
    memory: Any = ()


@dataclass(frozen=True, eq=False)
class Guide:
    """A teacher for the first `envs` of the training envs.

    Attributes:
      envs: how many envs (the first ones) it guides.
      teach: `(state, memory, prev_action, reset) -> (action (act_dim,), active (), memory)`
        for one env: its state before the step, the teacher's memory of the episode, the
        action of the previous step and whether this step starts an episode.
      memory: the teacher's memory of one env at an episode start (a pytree; () for none).
    """

    envs: int
    teach: Callable[..., tuple[jax.Array, jax.Array, Any]]
    memory: Any = ()

    def initial_memory(self, n: int) -> Any:
        """The memory of n envs at their episode starts, leaves (n, ...)."""
        return jax.tree.map(lambda x: jnp.broadcast_to(x, (n,) + jnp.shape(x)), self.memory)

    def apply(
        self, env_states: Any, actions: jax.Array, memory: Any = (), prev_actions=None, reset=None
    ) -> GuidedStep:
        """The actions the envs run, who chose them, and the teacher's view of every env.

        Args:
          env_states: the envs' states before the step, leaves (N, ...).
          actions: (N, act_dim) the policy's actions.
          memory: the teacher's memory, leaves (N, ...) (`initial_memory`).
          prev_actions: (N, act_dim) the actions of the previous step; reset: (N,) bool.
        """
        n = actions.shape[0]
        taught = jnp.arange(n) < self.envs
        if prev_actions is None:
            prev_actions = jnp.zeros_like(actions)
        if reset is None:
            reset = jnp.zeros((n,), bool)
        teacher, active, memory = jax.vmap(self.teach)(env_states, memory, prev_actions, reset)
        teacher = teacher.astype(actions.dtype)
        guided = taught & active
        return GuidedStep(
            actions=jnp.where(guided[:, None], teacher, actions),
            guided=guided,
            taught=taught,
            teacher_action=teacher,
            teacher_active=active,
            memory=memory,
        )


def make_guide(cfg: GuideConfig, env: Any, num_envs: int, plan: dict | None = None) -> Guide | None:
    """The guide of a `guide` section for an env (None for policy "none" or no envs).

    `plan` overrides fields of the two-touch teachers' plan (touch_grasp.TouchGrasp), for the
    probes that try other plans; it is refused for the other teachers.
    """
    envs = int(round(cfg.envs * num_envs))
    if cfg.policy == "none" or envs == 0:
        return None
    if cfg.policy not in ("finger_oracle", "finger_blind", "finger_touch", "finger_touch_arm"):
        raise InputError(f"guide.policy: unknown {cfg.policy!r}")
    if not hasattr(env, "config") or not hasattr(env.config, "tendons"):
        raise InputError(f"guide.policy {cfg.policy} needs the blind_grasp env")
    from jaxiil.arm import scripted, touch_grasp  # the agents know no env: imported when asked

    # an env that wraps the arm (the reality model, a mapped env) names its arm env and where
    # its arm state is: the teachers plan on the arm's design and read the simulated arm,
    # whatever the wrapper adds to it
    arm_state = getattr(env, "arm_state", lambda state: state)
    env = getattr(env, "arm_env", env)
    two_touch = cfg.policy in TWO_TOUCH_TEACHERS
    if plan and not two_touch:
        raise InputError(f"a plan override is for the two-touch teachers, not {cfg.policy}")
    if two_touch:
        fields = {
            "curl": cfg.curl,
            "root": cfg.root,
            **touch_grasp.VARIANTS[cfg.policy],
            **(plan or {}),
        }
        touch = touch_grasp.touch_teacher(env, **fields)
        teach = lambda state, *rest: touch(arm_state(state), *rest)  # noqa: E731
        return Guide(envs, teach, touch_grasp.TouchMemory.empty())
    if cfg.policy == "finger_blind":
        blind = scripted.blind_contact_teacher(env, cfg.approach_steps, curl=cfg.curl)
        teach = lambda state, *rest: blind(arm_state(state), *rest)  # noqa: E731
        return Guide(envs, teach, scripted.BlindMemory.empty())
    oracle = scripted.contact_teacher(env, cfg.approach_steps, curl=cfg.curl)
    return Guide(envs, lambda state, memory, prev, reset: (*oracle(arm_state(state)), memory))
