"""What a guided IIP does after a contact, beside what its grasp guide's teacher would do.

Rolls a run's IIP out deterministically (its newest iil checkpoint, or with `--average-last K`
the mean of the newest K checkpoints' weights) in fresh envs of the run's
config and, at every step after an episode's first contact, asks the teacher of the config's
`guide` section for its action on the same state (the teacher only watches: the IIP acts).
Prints the mean absolute difference per action, and the tendon commands and base speed of
both by control steps since the contact (docs/results.md, session 6). An IIP trained with a
phase head (`iil.phase_reading_weight`, jaxiil.agents.phase_reading) also gets the share of
steps its head reads right, by steps since the first contact, beside the best a clock does on
the same episodes (docs/results.md, session 23).

    python experiments/scripts/imitation_gap.py --run RUN [--config CFG] [--envs 128]
        [--average-last K] [--json]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from jaxiil.agents import distributions, phase_reading
from jaxiil.agents.checkpoint import average_actors
from jaxiil.agents.config import GuideConfig, load_config
from jaxiil.agents.envs import make_env
from jaxiil.agents.guide import make_guide
from jaxiil.agents.networks import Networks


def rollout(cfg, run: Path, n_envs: int, seed: int, average_last: int = 1):
    """(IIP actions, teacher actions, teacher active) stacked (steps, envs, ...), each env's
    success (envs,) bool, whether each env had touched before each step and the IIP's phase
    head's logit at it (steps, envs) (the logit None for an IIP without a head)."""
    env = make_env(cfg.env.name, cfg.env.kwargs)
    params = env.default_params
    guide_cfg = cfg.guide if cfg.guide.policy != "none" else GuideConfig(policy="finger_oracle")
    guide = make_guide(guide_cfg, env, n_envs)
    nets = Networks(int(env.observation_size), int(env.action_size), cfg.network)
    actor, _ = average_actors(run / "iil" / "checkpoints", average_last)
    keys = jax.random.split(jax.random.PRNGKey(seed), n_envs)
    obs, state = jax.vmap(env.reset, in_axes=(0, None))(keys, params)
    carry = nets.zero_state((n_envs,)).actor
    memory = guide.initial_memory(n_envs)
    prev = jnp.zeros((n_envs, nets.act_dim))
    reads = phase_reading.COLLECTION in actor

    @jax.jit
    def step(carry, obs, state, memory, prev):
        carry, (mean, _) = nets.actor_step(actor, carry, nets.policy_input(obs, prev))
        # the head reads the state the action comes from, which has seen this step's
        # observation and not the step's own contact: what it can know is whether the episode
        # had touched before the step (trained on the phase after it, it differs only at the
        # step of the touch, which nothing it has seen can show)
        logit = phase_reading.logits(actor, carry[-1]) if reads else jnp.zeros((n_envs,))
        phase_seen = state.encounter.astype(jnp.int32)
        action = distributions.mode(mean)
        g = guide.apply(state, action, memory, prev, jnp.zeros((n_envs,), bool))
        obs, state, _, _, _, info = env.step_batch(keys, state, action, params, kernel="auto")
        out = (action, g.teacher_action, g.teacher_active, logit, phase_seen)
        return carry, obs, state, g.memory, info, out

    out = []
    for _ in range(env.config.task.episode_steps):  # one episode: the envs end together
        carry, obs, state, memory, info, step_out = step(carry, obs, state, memory, prev)
        prev = step_out[0]
        out.append(tuple(np.asarray(x) for x in step_out))
    iip, teacher, active, logit, phase = (np.stack(x) for x in zip(*out, strict=True))
    return iip, teacher, active, np.asarray(info["success"], bool), phase, logit if reads else None


def base_cosine(a: np.ndarray, t: np.ndarray, min_speed: float = 0.1) -> float | None:
    """Mean cosine between two base commands (n, 2) over the rows where both move faster than
    `min_speed`: 1 when the IIP heads where its teacher does, 0 when unrelated. A mean command
    that only shrinks (the IIP unsure when to turn) keeps it near 1; one that heads elsewhere
    (unsure where to go) does not."""
    va, vt = np.linalg.norm(a, axis=1), np.linalg.norm(t, axis=1)
    both = (va > min_speed) & (vt > min_speed)
    if not both.any():
        return None
    return float(np.mean(np.sum(a[both] * t[both], axis=1) / (va[both] * vt[both])))


def summary(iip, teacher, active, success) -> dict:
    """Per step since the contact (1 at it): the mean tendon commands and base speeds of both,
    the cosine of their base commands, and the mean |IIP - teacher| over the lifted episodes and
    the others. iip, teacher (T, N, 4); active (T, N) bool; success (N,) bool."""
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
                "base_cosine": base_cosine(a[:, 2:], t[:, 2:]),
            }
        )

    def mean_abs(sel):
        return np.abs(iip - teacher)[sel].mean(0).round(3).tolist() if sel.any() else None

    lifted = np.broadcast_to(success, active.shape)
    return {
        "success": float(np.mean(success)),
        "encounter": float(active.any(axis=0).mean()),
        "mean_abs_difference": mean_abs(active),
        "mean_abs_difference_lifted": mean_abs(active & lifted),
        "mean_abs_difference_not_lifted": mean_abs(active & ~lifted),
        "by_steps_after_contact": rows,
    }


def phase_reading_summary(phase: np.ndarray, logit: np.ndarray) -> dict:
    """How well a phase head reads the touch, beside a clock, on the same episodes.

    phase (T, N) int: whether the env had touched before each step (what its observations can
    show); logit (T, N): the head's logit there. A step is read right where `logit > 0` matches
    the phase. The clock reads step t as the phase most of the N episodes have at t, the best
    any reader that sees only the time can do on them. By steps since the contact, 1 being the
    first step whose observation follows the first touch."""
    phase = phase.astype(bool)
    right = (logit > 0) == phase
    clock = (phase.mean(axis=1, keepdims=True) > 0.5) == phase
    since = np.cumsum(phase, axis=0)
    rows = []
    for d in (1, 2, 3, 5, 8, 12, 20):
        sel = since == d
        if sel.any():
            rows.append(
                {
                    "steps_after_contact": d,
                    "episodes": int(sel.sum()),
                    "read_right": float(right[sel].mean()),
                    "clock_right": float(clock[sel].mean()),
                }
            )
    before = ~phase
    return {
        "read_right_before_contact": float(right[before].mean()) if before.any() else None,
        "clock_right_before_contact": float(clock[before].mean()) if before.any() else None,
        "by_steps_after_contact": rows,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--run", required=True, type=Path, help="a jaxiil train run directory")
    ap.add_argument("--config", help="its config (default: the run's config.json)")
    ap.add_argument("--envs", type=int, default=128)
    ap.add_argument("--seed", type=int, default=5)
    ap.add_argument(
        "--average-last", type=int, default=1, metavar="K", help="mean of the newest K actors"
    )
    ap.add_argument("--json", action="store_true", help="print JSON instead of a table")
    args = ap.parse_args()
    if args.config:
        cfg = load_config(args.config)
    else:
        from jaxiil.agents.program import read_run_config

        cfg = read_run_config(args.run)
    *acted, phase, logit = rollout(cfg, args.run, args.envs, args.seed, args.average_last)
    res = summary(*acted)
    if logit is not None:
        res["phase_reading"] = phase_reading_summary(phase, logit)
    if args.json:
        print(json.dumps(res, indent=2))
        return
    pair = lambda v: ", ".join(f"{x:+.2f}" for x in v)  # noqa: E731
    four = lambda v: "-" if v is None else ", ".join(f"{x:.2f}" for x in v)  # noqa: E731
    print(
        f"success {res['success']:.3f}, encounter {res['encounter']:.3f}; mean |IIP - teacher| "
        f"after the contact (tendon 1, tendon 2, base x, base y): "
        f"{four(res['mean_abs_difference'])} (lifted: "
        f"{four(res['mean_abs_difference_lifted'])}; not: "
        f"{four(res['mean_abs_difference_not_lifted'])})"
    )
    print(
        "| steps after contact | n | IIP t1, t2 | teacher t1, t2 | IIP base speed | teacher "
        "| base cosine |"
    )
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for r in res["by_steps_after_contact"]:
        cos = "-" if r["base_cosine"] is None else f"{r['base_cosine']:+.2f}"
        print(
            f"| {r['steps_after_contact']} | {r['episodes']} | {pair(r['iip_tendons'])} | "
            f"{pair(r['teacher_tendons'])} | {r['iip_base_speed']:.2f} | "
            f"{r['teacher_base_speed']:.2f} | {cos} |"
        )
    if "phase_reading" in res:
        reading = res["phase_reading"]
        print(
            f"phase head: read right before the contact {reading['read_right_before_contact']:.2f} "
            f"(clock {reading['clock_right_before_contact']:.2f})"
        )
        print("| steps after contact | n | head reads right | clock |")
        print("| --- | --- | --- | --- |")
        for r in reading["by_steps_after_contact"]:
            print(
                f"| {r['steps_after_contact']} | {r['episodes']} | {r['read_right']:.2f} | "
                f"{r['clock_right']:.2f} |"
            )


if __name__ == "__main__":
    main()
