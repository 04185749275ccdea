"""How well do the grasp guide's teachers grasp after a search? (docs/training.md: the guide)

A raster scan (jaxiil.arm.baselines, tendons released) searches until the first contact; from
then on a teacher of jaxiil.arm.scripted acts: `oracle` (contact_teacher: the object's true
position), `blind` (blind_contact_teacher: an estimate from the base's own motion) or `touch`
(jaxiil.arm.touch_grasp: the blind two-touch grasp, which sweeps the raised finger into the
object before it curls) or `touch_arm` (the same, its first estimate from the arm's shape).
Prints,
per teacher, the success rate over all episodes and over those whose contact came early enough
for the whole plan (the elbow `approach_steps` after it, the curl done before the lift).

    python experiments/scripts/teacher_probe.py [--envs 256] [--approach 12] [--curl 0.65]
        [--seed 7] [--json]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from jaxiil.agents.config import GuideConfig
from jaxiil.agents.guide import make_guide
from jaxiil.arm import baselines
from jaxiil.arm.register import blind_grasp

CONFIG = Path(__file__).resolve().parents[1] / "configs" / "arm_graspable.yaml"


def probe(
    env,
    teacher: str,
    n_envs: int,
    approach: int,
    seed: int,
    curl: float = 0.65,
    params=None,
    cells: int = 1,
) -> dict | list[dict]:
    """One episode per env: the raster search, then `teacher` from the first contact.

    Args:
      params: None for the env's defaults, or per-env EnvParams (leaves [cells * n_envs, ...]):
        `cells` groups of `n_envs` envs, each group on the same `n_envs` placements (the keys
        repeat), as if each group were its own run of the probe.
    Returns:
      one row (dict) when `cells` is 1, else a list of one row per group.
    """
    cfg = env.config
    batch = cells * n_envs
    search = jnp.asarray(
        baselines.raster_actions(cfg, 0.08, n_steps=cfg.task.episode_steps), jnp.float32
    )
    policy = {
        "oracle": "finger_oracle",
        "blind": "finger_blind",
        "touch": "finger_touch",
        "touch_arm": "finger_touch_arm",
    }[teacher]
    section = GuideConfig(policy=policy, envs=1.0, approach_steps=approach, curl=curl)
    guide = make_guide(section, env, batch)
    memory = guide.initial_memory(batch)
    keys = jnp.tile(jax.random.split(jax.random.PRNGKey(seed), n_envs), (cells, 1))
    params_axis = None if params is None else 0
    if params is None:
        params = env.default_params
    _, state = jax.vmap(env.reset, in_axes=(0, params_axis))(keys, params)
    no_reset = jnp.zeros((batch,), bool)

    @jax.jit
    def step(state, memory, prev):
        a_search = search[jnp.minimum(state.step, search.shape[0] - 1)]
        g = guide.apply(state, a_search, memory, prev, no_reset)  # the teacher, once touched
        _, state, _, _, _, info = env.step_batch(
            keys, state, g.actions, params, params_axis=params_axis, kernel="auto"
        )
        return state, g.memory, g.actions, info

    prev = jnp.zeros((batch, 4))
    first = np.full(batch, -1)
    for k in range(cfg.task.episode_steps):  # one episode: the envs end together
        state, memory, prev, info = step(state, memory, prev)
        touched = np.asarray(info["encounter"])
        first[(first < 0) & touched] = k
    latest = cfg.task.task_steps - approach - 12  # elbow 6 + curl 6 steps (FingerGrasp)
    rows = [
        row(teacher, first_i, success_i, latest)
        for first_i, success_i in zip(
            first.reshape(cells, n_envs),
            np.asarray(info["success"]).reshape(cells, n_envs),
            strict=True,
        )
    ]
    return rows[0] if cells == 1 else rows


def row(teacher: str, first: np.ndarray, success: np.ndarray, latest: int) -> dict:
    """The probe's figures for one group of episodes: `first` [n] the step of the first contact
    (-1: none), `success` [n] whether the object was lifted."""
    early = (first >= 0) & (first <= latest)
    return {
        "teacher": teacher,
        "episodes": int(first.size),
        "encounter": float(np.mean(first >= 0)),
        "success": float(success.mean()),
        "early_contacts": int(early.sum()),
        "success_given_early": float(success[early].mean()) if early.any() else float("nan"),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--envs", type=int, default=256)
    ap.add_argument("--approach", type=int, default=12, help="guide.approach_steps")
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--curl", type=float, default=0.65, help="guide.curl: the curl's final command")
    ap.add_argument("--config", default=str(CONFIG), help="the env's YAML (finger routing)")
    ap.add_argument(
        "--teachers",
        nargs="+",
        default=["oracle", "blind", "touch", "touch_arm"],
        choices=["oracle", "blind", "touch", "touch_arm"],
    )
    ap.add_argument("--json", action="store_true", help="print JSON instead of a table")
    args = ap.parse_args()
    env = blind_grasp(config=args.config)
    rows = [probe(env, t, args.envs, args.approach, args.seed, args.curl) for t in args.teachers]
    if args.json:
        print(json.dumps(rows, indent=2))
        return
    print("| teacher | episodes | encounter | success | early contacts | success given early |")
    print("| --- | --- | --- | --- | --- | --- |")
    for r in rows:
        print(
            f"| {r['teacher']} | {r['episodes']} | {r['encounter']:.3f} | {r['success']:.3f} "
            f"| {r['early_contacts']} | {r['success_given_early']:.3f} |"
        )


if __name__ == "__main__":
    main()
