"""Two small tasks that follow docs/env_contract.md, to test the learner without the arm.

- `MemoryTask`: a cue c in {+1, -1} is shown only at the first step; later observations carry
  only the time. At the last step the reward is `c * a[0]`, so a policy without memory earns 0
  on average and picks the right sign in half the episodes (chance), while a recurrent one can
  earn 1. Phase 1 at the last step (the "contact" the decision depends on).
- `PointMass`: a damped 2-D point mass pushed by the action towards a random goal; reward
  `-distance`; success when within `success_radius` at the end. Phase 1 from the first step
  within `goal_radius` of the goal. The exploration reward is 1 per newly visited cell of a
  4 x 4 grid over the arena and coverage the visited share, so the exploration stage has
  something to learn too.

Both auto-reset on `terminated | truncated` and keep the pre-reset observation in
`info["terminal_obs"]`.
"""

from __future__ import annotations

from dataclasses import dataclass

import jax
import jax.numpy as jnp
from flax import struct


def _auto_reset(reset_fn, key, params, done, obs, state):
    """Replace (obs, state) by a fresh episode's where done (tree-wide select, gymnax style)."""
    new_obs, new_state = reset_fn(key, params)
    pick = lambda a, b: jnp.where(done, a, b)  # noqa: E731
    return pick(new_obs, obs), jax.tree.map(pick, new_state, state)


def _clean_action(action: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Non-finite entries to 0 (counted), the rest clipped to [-1, 1]."""
    finite = jnp.isfinite(action)
    return jnp.clip(jnp.where(finite, action, 0.0), -1.0, 1.0), jnp.sum(~finite).astype(jnp.int32)


@struct.dataclass
class MemoryParams:
    """No randomisable physics; a placeholder so the API matches (params pytree)."""

    reward_scale: float = 1.0


@struct.dataclass
class MemoryState:
    t: jax.Array  # () int32 step within the episode
    cue: jax.Array  # () float32, +1 or -1


@dataclass(frozen=True)
class MemoryTask:
    """Remember a sign shown at step 0 and output it at step `length - 1`.

    `hidden_cue`: the cue is never shown (the observation carries 0 in its place), so no policy
    can do better than chance; `privileged`: the info carries the cue as the critics'
    privileged state (info["privileged"], info["next_privileged"], (1,)). Together they check an
    asymmetric critic: only a critic that takes the privileged cue can value the last action.
    """

    length: int = 4
    hidden_cue: bool = False
    privileged: bool = False

    def __post_init__(self) -> None:
        if not isinstance(self.length, int) or self.length < 2:
            raise ValueError("length must be an integer >= 2")

    @property
    def privileged_size(self) -> int:
        return 1 if self.privileged else 0

    @property
    def observation_size(self) -> int:
        return 2

    @property
    def action_size(self) -> int:
        return 1

    @property
    def default_params(self) -> MemoryParams:
        return MemoryParams()

    def _obs(self, state: MemoryState) -> jax.Array:
        cue_seen = jnp.where((state.t == 0) & (not self.hidden_cue), state.cue, 0.0)
        return jnp.stack([cue_seen, state.t / (self.length - 1)]).astype(jnp.float32)

    def reset(self, key: jax.Array, params: MemoryParams) -> tuple[jax.Array, MemoryState]:
        cue = jnp.where(jax.random.bernoulli(key), 1.0, -1.0).astype(jnp.float32)
        state = MemoryState(t=jnp.zeros((), jnp.int32), cue=cue)
        return self._obs(state), state

    def step(self, key, state: MemoryState, action, params: MemoryParams):
        action, n_bad = _clean_action(action)
        last = state.t == self.length - 1
        reward = jnp.where(last, params.reward_scale * state.cue * action[0], 0.0)
        nxt = MemoryState(t=state.t + 1, cue=state.cue)
        terminal_obs = jnp.where(last, self._obs(state), self._obs(nxt))
        obs, new_state = _auto_reset(self.reset, key, params, last, terminal_obs, nxt)
        info = {
            "terminal_obs": terminal_obs,
            "phase": last.astype(jnp.int32),
            "reward_exploration": reward,
            "reward_grasp": reward,
            "success": last & (state.cue * action[0] > 0),
            "encounter": last,
            "coverage": (state.t + 1) / self.length,
            "blowup": jnp.zeros((), bool),
            "nan_action": n_bad,
        }
        if self.privileged:  # the cue of the step's state and of the state after it
            info["privileged"] = state.cue[None]
            info["next_privileged"] = nxt.cue[None]
        return obs, new_state, reward, last, jnp.zeros((), bool), info


@struct.dataclass
class PointMassParams:
    """Physics constants (vmap over them to randomise)."""

    damping: float = 0.7  # velocity kept per step
    gain: float = 0.3  # velocity added per unit action per step
    dt: float = 0.25  # position change per unit velocity per step
    arena: float = 1.5  # positions are clipped to [-arena, arena]^2


@struct.dataclass
class PointMassState:
    pos: jax.Array  # (2,)
    vel: jax.Array  # (2,)
    goal: jax.Array  # (2,)
    t: jax.Array  # () int32
    touched: jax.Array  # () bool: has been within goal_radius
    visited: jax.Array  # (16,) bool: cells of a 4 x 4 grid


@dataclass(frozen=True)
class PointMass:
    """Drive a 2-D point mass to a random goal within `max_steps` steps."""

    max_steps: int = 25
    goal_radius: float = 0.3
    success_radius: float = 0.15

    @property
    def observation_size(self) -> int:
        return 4

    @property
    def action_size(self) -> int:
        return 2

    @property
    def default_params(self) -> PointMassParams:
        return PointMassParams()

    def _cell(self, pos, params):
        ij = jnp.clip(((pos + params.arena) / (2 * params.arena) * 4).astype(jnp.int32), 0, 3)
        return ij[0] * 4 + ij[1]

    def _obs(self, state: PointMassState) -> jax.Array:
        return jnp.concatenate([state.goal - state.pos, state.vel]).astype(jnp.float32)

    def reset(self, key, params: PointMassParams):
        k1, k2 = jax.random.split(key)
        pos = jax.random.uniform(k1, (2,), minval=-1.0, maxval=1.0)
        goal = jax.random.uniform(k2, (2,), minval=-1.0, maxval=1.0)
        visited = jnp.zeros(16, bool).at[self._cell(pos, params)].set(True)
        dist = jnp.linalg.norm(goal - pos)
        state = PointMassState(
            pos=pos,
            vel=jnp.zeros(2),
            goal=goal,
            t=jnp.zeros((), jnp.int32),
            touched=dist < self.goal_radius,
            visited=visited,
        )
        return self._obs(state), state

    def step(self, key, state: PointMassState, action, params: PointMassParams):
        action, n_bad = _clean_action(action)
        vel = params.damping * state.vel + params.gain * action
        pos = jnp.clip(state.pos + params.dt * vel, -params.arena, params.arena)
        dist = jnp.linalg.norm(state.goal - pos)
        cell = self._cell(pos, params)
        new_cell = ~state.visited[cell]
        visited = state.visited.at[cell].set(True)
        phase = (state.touched | (dist < self.goal_radius)).astype(jnp.int32)
        nxt = PointMassState(
            pos=pos, vel=vel, goal=state.goal, t=state.t + 1, touched=phase == 1, visited=visited
        )
        truncated = nxt.t >= self.max_steps
        terminal_obs = self._obs(nxt)
        obs, new_state = _auto_reset(self.reset, key, params, truncated, terminal_obs, nxt)
        reward = -dist
        info = {
            "terminal_obs": terminal_obs,
            "phase": phase,
            "reward_exploration": new_cell.astype(jnp.float32),
            "reward_grasp": reward,
            "success": truncated & (dist < self.success_radius),
            "encounter": phase == 1,
            "coverage": jnp.mean(visited.astype(jnp.float32)),
            "blowup": jnp.zeros((), bool),
            "nan_action": n_bad,
        }
        return obs, new_state, reward, jnp.zeros((), bool), truncated, info
