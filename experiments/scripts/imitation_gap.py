"""What a guided IIP does after a contact, beside what its grasp guide's teacher would do.

Rolls a run's IIP out deterministically (its newest iil checkpoint) in fresh envs of the run's
config and, at every step after an episode's first contact, asks the teacher of the config's
`guide` section for its action on the same state (the teacher only watches: the IIP acts).
Prints the mean absolute difference per action, and the tendon commands and base speed of
both by control steps since the contact (docs/results.md, session 6).

    python experiments/scripts/imitation_gap.py --run RUN [--config CFG] [--envs 128] [--json]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from jaxiil.agents import distributions
from jaxiil.agents.checkpoint import restore_actor
from jaxiil.agents.config import GuideConfig, load_config
from jaxiil.agents.envs import make_env
from jaxiil.agents.guide import make_guide
from jaxiil.agents.networks import Networks


def rollout(cfg, run: Path, n_envs: int, seed: int):
    """(IIP actions, teacher actions, teacher active) stacked (steps, envs, ...) and success."""
    env = make_env(cfg.env.name, cfg.env.kwargs)
    params = env.default_params
    guide_cfg = cfg.guide if cfg.guide.policy != "none" else GuideConfig(policy="finger_oracle")
    guide = make_guide(guide_cfg, env, n_envs)
    nets = Networks(int(env.observation_size), int(env.action_size), cfg.network)
    actor, _ = restore_actor(run / "iil" / "checkpoints")
    keys = jax.random.split(jax.random.PRNGKey(seed), n_envs)
    obs, state = jax.vmap(env.reset, in_axes=(0, None))(keys, params)
    carry = nets.zero_state((n_envs,)).actor
    memory = guide.initial_memory(n_envs)
    prev = jnp.zeros((n_envs, nets.act_dim))

    @jax.jit
    def step(carry, obs, state, memory, prev):
        carry, (mean, _) = nets.actor_step(actor, carry, nets.policy_input(obs, prev))
        action = distributions.mode(mean)
        g = guide.apply(state, action, memory, prev, jnp.zeros((n_envs,), bool))
        obs, state, _, _, _, info = env.step_batch(keys, state, action, params, kernel="auto")
        return carry, obs, state, g.memory, action, g.teacher_action, g.teacher_active, info

    out = []
    for _ in range(env.config.task.episode_steps):  # one episode: the envs end together
        carry, obs, state, memory, prev, teach, active, info = step(carry, obs, state, memory, prev)
        out.append((np.asarray(prev), np.asarray(teach), np.asarray(active)))
    iip, teacher, active = (np.stack(x) for x in zip(*out, strict=True))
    return iip, teacher, active, float(np.mean(info["success"]))


def summary(iip, teacher, active, success) -> dict:
    since = np.cumsum(active, axis=0)  # control steps since the contact, 1 at the first
    rows = []
    for d in (1, 4, 8, 12, 14, 16, 18, 20, 24):
        sel = (since == d) & active
        if not sel.any():
            continue
        a, t = iip[sel], teacher[sel]
        rows.append(
            {
                "steps_after_contact": d,
                "episodes": int(sel.sum()),
                "iip_tendons": a[:, :2].mean(0).round(3).tolist(),
                "teacher_tendons": t[:, :2].mean(0).round(3).tolist(),
                "iip_base_speed": float(np.linalg.norm(a[:, 2:], axis=1).mean()),
                "teacher_base_speed": float(np.linalg.norm(t[:, 2:], axis=1).mean()),
            }
        )
    diff = np.abs(iip - teacher)[active] if active.any() else np.full((1, iip.shape[-1]), np.nan)
    return {
        "success": success,
        "encounter": float(active.any(axis=0).mean()),
        "mean_abs_difference": diff.mean(0).round(3).tolist(),
        "by_steps_after_contact": rows,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--run", required=True, type=Path, help="a jaxiil train run directory")
    ap.add_argument("--config", help="its config (default: the run's config.json)")
    ap.add_argument("--envs", type=int, default=128)
    ap.add_argument("--seed", type=int, default=5)
    ap.add_argument("--json", action="store_true", help="print JSON instead of a table")
    args = ap.parse_args()
    if args.config:
        cfg = load_config(args.config)
    else:
        from jaxiil.agents.program import read_run_config

        cfg = read_run_config(args.run)
    res = summary(*rollout(cfg, args.run, args.envs, args.seed))
    if args.json:
        print(json.dumps(res, indent=2))
        return
    pair = lambda v: ", ".join(f"{x:+.2f}" for x in v)  # noqa: E731
    print(
        f"success {res['success']:.3f}, encounter {res['encounter']:.3f}; mean |IIP - teacher| "
        f"after the contact (tendon 1, tendon 2, base x, base y): "
        f"{', '.join(f'{x:.2f}' for x in res['mean_abs_difference'])}"
    )
    print("| steps after contact | n | IIP t1, t2 | teacher t1, t2 | IIP base speed | teacher |")
    print("| --- | --- | --- | --- | --- | --- |")
    for r in res["by_steps_after_contact"]:
        print(
            f"| {r['steps_after_contact']} | {r['episodes']} | {pair(r['iip_tendons'])} | "
            f"{pair(r['teacher_tendons'])} | {r['iip_base_speed']:.2f} | "
            f"{r['teacher_base_speed']:.2f} |"
        )


if __name__ == "__main__":
    main()
