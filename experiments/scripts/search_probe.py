"""What a run's search leaves to grasp: its exploration reference until the first touch, then a
guide's teacher (docs/results.md, session 9).

Rolls the run's frozen exploration reference out deterministically in fresh envs of the run's
config; from each episode's encounter on, the teacher of `--teacher` (a `guide.policy`) acts
instead. Prints how often the search touched the object (its first contact, and its encounter:
the same step unless `task.encounter_force` sets a firm push), how high the first contact was,
how often the object fell before any encounter, how often it was knocked over within 3 control
steps of the encounter and how far it had moved by then (the search's own doing: the teacher
has had at most 3 steps), the teacher's success, and for the blind teachers the error of
their first estimate of the object's place and the success at each size of that error. For the
two-touch teachers it also says where their plan loses the object (session 19): in which of
its modes the object was knocked over (and, in the reposition, how many steps into it), which
mode the curl came from, and how many curls followed a second touch.

    python experiments/scripts/search_probe.py --run RUN [--teacher finger_touch_arm]
        [--envs 128] [--curl 0.65] [--seed 11] [--env-config ARM_YAML]
        [--plan FIELD=VALUE ...] [--json]

`--env-config` rolls the same search out on another arm file's objects (and its
`task.encounter_force`) in place of the run's. `--plan` tries another two-touch plan: any
scalar field of jaxiil.arm.touch_grasp.TouchGrasp (`--plan root=0.07 keep_out=0.12`).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from jaxiil.agents import distributions
from jaxiil.agents.checkpoint import restore_actor
from jaxiil.agents.config import GuideConfig
from jaxiil.agents.envs import make_env
from jaxiil.agents.guide import make_guide
from jaxiil.agents.networks import Networks
from jaxiil.agents.program import read_run_config
from jaxiil.arm import touch_grasp

SOON = 3  # control steps after the touch still counted as the search's doing
ERROR_BINS = ((0.0, 0.02), (0.02, 0.04), (0.04, 0.06), (0.06, np.inf))  # m, first estimates


def probe(
    run: Path,
    teacher: str,
    n_envs: int,
    seed: int,
    env_config: str | None = None,
    curl: float = 0.65,
    plan: dict | None = None,
) -> dict:
    cfg = read_run_config(run)
    kwargs = cfg.env.kwargs if env_config is None else {**cfg.env.kwargs, "config": env_config}
    env = make_env(cfg.env.name, kwargs)
    params = env.default_params
    guide = make_guide(GuideConfig(policy=teacher, envs=1.0, curl=curl), env, n_envs, plan)
    nets = Networks(int(env.observation_size), int(env.action_size), cfg.network)
    actor, _ = restore_actor(run / "exploration" / "checkpoints")
    keys = jax.random.split(jax.random.PRNGKey(seed), n_envs)
    obs, state = jax.vmap(env.reset, in_axes=(0, None))(keys, params)
    carry = nets.zero_state((n_envs,)).actor
    memory = guide.initial_memory(n_envs)
    prev = jnp.zeros((n_envs, nets.act_dim))
    no_reset = jnp.zeros((n_envs,), bool)

    @jax.jit
    def step(carry, obs, state, memory, prev):
        carry, (mean, _) = nets.actor_step(actor, carry, nets.policy_input(obs, prev))
        g = guide.apply(state, distributions.mode(mean), memory, prev, no_reset)
        obs, state, _, _, _, info = env.step_batch(keys, state, g.actions, params, kernel="auto")
        return carry, obs, state, g.memory, g.actions, info

    start = np.asarray(state.obj.position[:, :2])
    first = np.full(n_envs, -1)
    touched_at = np.full(n_envs, -1)  # the first contact (a substep's peak), push or graze
    touch_height = np.full(n_envs, np.nan)  # m, mean height of the elements touching then
    knocked_at = np.full(n_envs, -1)
    knocked_mode = np.full(n_envs, -1)  # a two-touch teacher's mode at the knock-over
    knocked_since = np.full(n_envs, -1)  # control steps into that mode, the knock's included
    curled_from = np.full(n_envs, -1)  # and the mode it curled from
    second_touch = np.zeros(n_envs, bool)  # the sweep ended on a touch (not on time)
    last_mode, touching = np.zeros(n_envs, int), np.zeros(n_envs, bool)
    error = np.full(n_envs, np.nan)
    places = []
    for k in range(env.config.task.episode_steps):  # one episode: the envs end together
        carry, obs, state, memory, prev, info = step(carry, obs, state, memory, prev)
        first[(first < 0) & np.asarray(info["encounter"])] = k
        contact = np.asarray(info["contact"])  # (envs, n)
        fresh_touch = (touched_at < 0) & contact.any(axis=1)
        if fresh_touch.any():
            x = np.asarray(state.rod.x)  # (envs, 3, n + 1); the state is the step's end
            z = 0.5 * (x[:, 2, 1:] + x[:, 2, :-1])
            height = np.sum(z * contact, axis=1) / np.maximum(contact.sum(axis=1), 1)
            touch_height[fresh_touch] = height[fresh_touch]
            touched_at[fresh_touch] = k
        fresh_knock = (knocked_at < 0) & np.asarray(info["knocked_over"])
        knocked_at[fresh_knock] = k
        if hasattr(memory, "mode"):
            mode = np.asarray(memory.mode)
            knocked_mode[fresh_knock] = mode[fresh_knock]
            knocked_since[fresh_knock] = np.asarray(memory.since)[fresh_knock]
            curls = (mode == touch_grasp.CURL) & (last_mode != touch_grasp.CURL)
            curled_from[curls] = last_mode[curls]
            # the teacher read the contact of the step before (state.contact_prev)
            second_touch |= curls & (last_mode == touch_grasp.SWEEP) & touching
            last_mode = mode
        touching = contact.any(axis=1)
        places.append(np.asarray(state.obj.position[:, :2]))
        if hasattr(memory, "mode"):  # a two-touch teacher: its estimate once it is made
            fresh = (np.asarray(memory.mode) == 1) & (np.asarray(memory.since) == 1)
        elif hasattr(memory, "fixed"):  # the one-touch blind teacher: fixed at the contact
            fresh = np.asarray(memory.fixed) & np.isnan(error)
        else:
            fresh = None
        if fresh is not None:
            error[fresh] = np.linalg.norm(
                np.asarray(memory.estimate)[fresh] - places[-1][fresh], axis=1
            )
    success = np.asarray(info["success"])
    touched = first >= 0
    places = np.stack(places)
    soon = np.clip(first + SOON, 0, len(places) - 1)
    moved = np.linalg.norm(places[soon, np.arange(n_envs)] - start, axis=1)
    knocked_soon = (knocked_at >= 0) & (knocked_at <= first + SOON) & touched
    knocked = knocked_at >= 0
    knocked_first = knocked & (~touched | (knocked_at < first))  # toppled before any encounter
    out = {
        "run": str(run),
        "env_config": env_config,
        "teacher": teacher,
        "episodes": n_envs,
        "contact": float((touched_at >= 0).mean()),
        "median_first_contact_height_m": (
            float(np.nanmedian(touch_height)) if np.isfinite(touch_height).any() else None
        ),
        "encounter": float(touched.mean()),
        "knocked_before_the_encounter": float(knocked_first.mean()),
        "median_first_touch_step": float(np.median(first[touched])) if touched.any() else None,
        "knocked_within_3_steps": float(knocked_soon.mean()),
        "median_moved_by_then_m": float(np.median(moved[touched])) if touched.any() else None,
        "knocked_by_the_end": float(knocked.mean()),
        "success": float(success.mean()),
    }
    if np.isfinite(error).any():
        out["estimate_error_median_m"] = float(np.nanmedian(error))
        out["estimate_error_p90_m"] = float(np.nanquantile(error, 0.9))
        # whether the teacher's failures follow its first estimate's error
        for lo, hi in ERROR_BINS:
            inside = (error >= lo) & (error < hi)
            out[f"success_error_{100 * lo:.0f}_{100 * hi:.0f}cm"] = (
                f"{int(success[inside].sum())}/{int(inside.sum())}"
            )
    if teacher in touch_grasp.VARIANTS:  # where the two-touch plan loses the object
        names = ["search", "reposition", "raise", "sweep", "curl"]
        out["knocked_in_mode"] = {n: int((knocked_mode == i).sum()) for i, n in enumerate(names)}
        out["knocked_steps_into_the_reposition"] = sorted(
            int(k) for k in knocked_since[knocked_mode == touch_grasp.REPOSITION]
        )
        out["curled_from"] = {n: int((curled_from == i).sum()) for i, n in enumerate(names)}
        out["curled_after_a_second_touch"] = int(second_touch.sum())
    return out


def parse_plan(items: list[str]) -> dict:
    """`FIELD=VALUE` strings as TouchGrasp overrides, each value of its field's type."""
    defaults = {f.name: f.default for f in dataclasses.fields(touch_grasp.TouchGrasp)}
    plan = {}
    for item in items:
        name, sep, value = item.partition("=")
        if not sep or name not in defaults or isinstance(defaults[name], tuple):
            settable = sorted(k for k, v in defaults.items() if not isinstance(v, tuple))
            raise SystemExit(f"--plan {item!r}: expected FIELD=VALUE with FIELD one of {settable}")
        kind = type(defaults[name])
        try:
            plan[name] = kind(value)
        except ValueError:
            message = f"--plan {item!r}: {name} takes a value of type {kind.__name__}"
            raise SystemExit(message) from None
    return plan


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--run", required=True, type=Path, help="a run with an exploration stage")
    ap.add_argument(
        "--teacher",
        default="finger_oracle",
        choices=["finger_oracle", "finger_blind", "finger_touch", "finger_touch_arm"],
    )
    ap.add_argument("--envs", type=int, default=128)
    ap.add_argument("--curl", type=float, default=0.65, help="guide.curl: the curl's final command")
    ap.add_argument("--seed", type=int, default=11)
    ap.add_argument(
        "--env-config", default=None, help="an arm config YAML in place of the run's (its objects)"
    )
    ap.add_argument(
        "--plan",
        nargs="*",
        default=[],
        metavar="FIELD=VALUE",
        help="two-touch plan fields to override (touch_grasp.TouchGrasp), e.g. keep_out=0.12",
    )
    ap.add_argument("--json", action="store_true", help="print JSON instead of lines")
    args = ap.parse_args()
    plan = parse_plan(args.plan)
    res = probe(args.run, args.teacher, args.envs, args.seed, args.env_config, args.curl, plan)
    res["plan"] = plan
    if args.json:
        print(json.dumps(res, indent=2))
        return
    for k, v in res.items():
        print(f"{k:28s} {v:.3f}" if isinstance(v, float) else f"{k:28s} {v}")


if __name__ == "__main__":
    main()
