"""Which of the scripted grasp's plans lifts which object: lifts over radius x plan (session 17).

The privileged grasp (jaxiil.arm.scripted.act, `finger_oracle`'s plan run from the episode's
first step, the object's true position read) stands the base so that the object's centre lies
`reach` along the finger and `side` across it from the finger's root, raises the finger beside
it and curls it round, tendon 2 ending at `curl`. Its defaults are one plan for every object.
This script runs plans on objects of one radius at a time (mass, radius and friction fixed, no
draws) and prints, per cell, how often the object is lifted, knocked over and how far the
finger wrapped it. The offset across is given as the gap `side - radius`: the room between the
object's surface and the finger's line.

What it found on arm_stable_20s.yaml's arm (32 episodes a cell): at 0.12 kg a 2 cm object is
lifted in 5 of 32 episodes at the default side (4.8 cm, a 2.8 cm gap) and in 31 of 32 at a
1.8 cm gap; at 0.13-0.15 kg the default curl 0.65 lifts no 2 cm object at the gaps tried, and
at 0.15 kg, a 1.8 cm gap and a 12-step approach, curl 0.7 lifts 72-91 % of every width from 2 to
3 cm (jaxiil/arm/scripted.py).

Every cell runs in one batch on one compiled step: the objects go in through per-env
`EnvParams.ranges` ([r, r]), the plan's numbers as per-env arrays.

    python experiments/scripts/grasp_plan_sweep.py
        [--config experiments/configs/arm_stable_20s.yaml]
        [--radii 0.02 0.025 0.03] [--gaps 0.013 0.018 0.023] [--reaches 0.02] [--curls 0.65]
        [--mass 0.12] [--friction 0.75] [--envs 32] [--approach 18] [--seed 7] [--json]
"""

from __future__ import annotations

import argparse
import itertools
import json
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

CONFIG = Path(__file__).resolve().parents[1] / "configs" / "arm_stable_20s.yaml"


def cell_params(params, radius, mass, friction):
    """One env's EnvParams with its object fixed (every range [v, v])."""
    fixed = lambda v: jnp.full((2,), v, jnp.float32)  # noqa: E731
    return params.replace(
        ranges=params.ranges.replace(
            object_radius=fixed(radius), object_mass=fixed(mass), object_friction=fixed(friction)
        )
    )


def object_params(env, radius, mass, friction):
    """Per-env EnvParams, each env's object fixed: radius, mass, friction are [n] arrays."""
    as_f32 = lambda v: jnp.asarray(v, jnp.float32)  # noqa: E731
    return jax.vmap(cell_params, in_axes=(None, 0, 0, 0))(
        env.default_params, as_f32(radius), as_f32(mass), as_f32(friction)
    )


def sweep(env, cells: list[dict], n_envs: int, seed: int, approach: int = 18) -> list[dict]:
    """Run the plan once per env, `n_envs` envs a cell; returns one row a cell.

    Args:
      env: a blind_grasp env with the finger routing.
      cells: dicts with radius, mass, friction, gap (side - radius), reach (metres, kg) and
        curl (tendon 2's final command).
      approach: control steps the base has to reach the grasp point before the elbow rises.
    """
    from jaxiil.arm import scripted

    cfg = env.config
    scripted.policy(env, approach_steps=approach)  # refuses a plan longer than the task
    plan = scripted.finger_grasp(env, approach_steps=approach)
    step_size = cfg.base.speed * cfg.task.control_dt
    per_env = lambda key: np.repeat([c[key] for c in cells], n_envs).astype(np.float32)  # noqa: E731
    radius, mass, friction = per_env("radius"), per_env("mass"), per_env("friction")
    side = jnp.asarray(radius + per_env("gap"))
    reach = jnp.asarray(per_env("reach"))
    curl = jnp.asarray(per_env("curl"))
    batch = len(cells) * n_envs
    params = object_params(env, radius, mass, friction)
    keys = jax.random.split(jax.random.PRNGKey(seed), batch)
    _, state = jax.vmap(env.reset)(keys, params)

    def action(side_i, reach_i, curl_i, state_i):
        p = plan.replace(side=side_i, reach=reach_i, curl=curl_i)
        return scripted.act(p, step_size, state_i.step, state_i)

    @jax.jit
    def step(state):
        a = jax.vmap(action)(side, reach, curl, state)
        out = env.step_batch(keys, state, a, params, params_axis=0, kernel="auto")
        state, info = out[1], out[5]
        return state, info

    best_enclosure = np.zeros(batch)
    for _ in range(cfg.task.episode_steps):  # one episode: the envs end together
        state, info = step(state)
        best_enclosure = np.maximum(best_enclosure, np.asarray(info["enclosure"]))
    success = np.asarray(info["success"]).reshape(len(cells), n_envs)
    knocked = np.asarray(info["knocked_over"]).reshape(len(cells), n_envs)
    blown = np.asarray(info["blowup"]).reshape(len(cells), n_envs)
    enclosure = best_enclosure.reshape(len(cells), n_envs)
    return [
        {
            **c,
            "side": c["radius"] + c["gap"],
            "episodes": n_envs,
            "lifted": float(success[i].mean()),
            "knocked_over": float(knocked[i].mean()),
            "blown_up": float(blown[i].mean()),
            "median_best_enclosure": float(np.median(enclosure[i])),
        }
        for i, c in enumerate(cells)
    ]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default=str(CONFIG), help="the env's YAML (finger routing)")
    ap.add_argument("--radii", type=float, nargs="+", default=[0.02, 0.025, 0.03, 0.035])
    ap.add_argument(
        "--gaps",
        type=float,
        nargs="+",
        default=[0.008, 0.013, 0.018, 0.023, 0.028],
        help="side - radius, m: the room between the object and the finger's line",
    )
    ap.add_argument(
        "--reaches",
        type=float,
        nargs="+",
        default=[0.02],
        help="the object's centre along the finger from its root, m",
    )
    ap.add_argument(
        "--curls",
        type=float,
        nargs="+",
        default=[0.65],
        help="tendon 2's command at the end of the curl, in [-1, 1]",
    )
    ap.add_argument("--mass", type=float, default=0.12, help="kg")
    ap.add_argument("--friction", type=float, default=0.75, help="arm-object Coulomb coefficient")
    ap.add_argument("--envs", type=int, default=32, help="episodes a cell")
    ap.add_argument(
        "--approach",
        type=int,
        default=18,
        help="control steps from the start to the elbow's rise (the plan's default)",
    )
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--json", action="store_true", help="print JSON instead of a table")
    args = ap.parse_args()
    for name in ("radii", "gaps"):
        bad = [v for v in getattr(args, name) if not v > 0.0]
        if bad:
            ap.error(f"--{name}: every value must be > 0, got {bad}")
    if not args.mass > 0.0 or not args.friction >= 0.0 or args.envs < 1 or args.approach < 1:
        ap.error("--mass must be > 0, --friction >= 0, --envs >= 1 and --approach >= 1")

    from jaxiil.arm.register import blind_grasp

    env = blind_grasp(config=args.config)
    cells = [
        {
            "radius": r,
            "gap": g,
            "reach": reach,
            "curl": c,
            "mass": args.mass,
            "friction": args.friction,
        }
        for r, g, reach, c in itertools.product(args.radii, args.gaps, args.reaches, args.curls)
    ]
    rows = sweep(env, cells, args.envs, args.seed, args.approach)
    if args.json:
        print(json.dumps({"config": args.config, "rows": rows}, indent=2))
        return
    print(
        "| radius (m) | gap (m) | side (m) | reach (m) | curl | lifted | knocked over "
        "| wrap (turns) |"
    )
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    for r in rows:
        print(
            f"| {r['radius']:.3f} | {r['gap']:.3f} | {r['side']:.3f} | {r['reach']:.3f} "
            f"| {r['curl']:.2f} | "
            f"{r['lifted']:.2f} | {r['knocked_over']:.2f} | {r['median_best_enclosure']:.2f} |"
        )


if __name__ == "__main__":
    main()
