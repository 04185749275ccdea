"""How often random commands blow up an arm design, by channel friction, stall tension and step.

    python experiments/scripts/random_command_blowups.py [--config ARM.yaml (the graspable arm)]
        [--friction 0,0.15,0.4] [--stall 0] [--dt 2e-4] [--friction-length 5e-4] [--envs 32]
        [--effects "stiffness=0.2;stiffness=0.2,damping=0.5" (each set in the reality model;
         --friction unused)] [--hold 5]

Every env holds a uniform random command for `--hold` control steps (tendons in [-1, 1], base in
[-0.3, 0.3]; `--corners`: each at -1 or +1) for one episode, from the same keys and commands for
every setting; printed: how many envs blew up and when. This is what separates a model's
instability from a policy's.
"""

from __future__ import annotations

import argparse
import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from jaxiil.arm import config as arm_config
from jaxiil.arm import env as arm_env


def blowups(
    env, params, envs: int, seed: int = 0, hold: int = 5, corners: bool = False
) -> list[int]:
    """The control step at which each env first blew up (-1: never)."""
    p = jax.tree.map(lambda a: jnp.broadcast_to(a, (envs, *a.shape)), params)
    keys = jax.random.split(jax.random.key(seed), envs)
    _, state = jax.jit(jax.vmap(env.reset))(keys, p)
    step = jax.jit(jax.vmap(env.step))
    rng = np.random.default_rng(seed)
    first = np.full(envs, -1)
    for t in range(
        int(
            env.arm_env.config.task.episode_steps
            if hasattr(env, "arm_env")
            else env.config.task.episode_steps
        )
    ):
        if t % hold == 0:
            act = rng.uniform(-1, 1, (envs, 4))
            if corners:  # a saturated policy's commands: every component at -1 or +1
                act = np.sign(act)
            act[:, 2:] *= 0.3
        _, state, _, _, _, info = step(keys, state, jnp.asarray(act, jnp.float32), p)
        blown = np.asarray(info["blowup"])
        first[blown & (first < 0)] = t
    return first.tolist()


def main() -> None:
    parser = argparse.ArgumentParser(description=(__doc__ or "").split("\n")[0])
    parser.add_argument("--config", default="experiments/configs/arm_graspable.yaml")
    parser.add_argument("--friction", default="0,0.15,0.4", help="mu values, comma separated")
    parser.add_argument("--stall", type=float, default=0.0, help="tendons.stall_tension, N")
    parser.add_argument("--dt", type=float, default=None, help="task.dt, s")
    parser.add_argument("--friction-length", type=float, default=None, help="m")
    parser.add_argument("--envs", type=int, default=32)
    parser.add_argument("--hold", type=int, default=5, help="control steps a command is held")
    parser.add_argument("--corners", action="store_true", help="commands at -1 or +1 only")
    parser.add_argument(
        "--effects", default=None, help="reality-model effect sets, ';' between sets (A=1,B=2;C=3)"
    )
    args = parser.parse_args()
    cfg = arm_config.load(args.config)
    td = dataclasses.replace(cfg.tendons, stall_tension=args.stall)
    if args.friction_length is not None:
        td = dataclasses.replace(td, friction_length=args.friction_length)
    cfg = dataclasses.replace(cfg, tendons=td)
    if args.dt is not None:
        cfg = dataclasses.replace(cfg, task=dataclasses.replace(cfg.task, dt=args.dt))
    print(f"{args.config}: dt {cfg.task.dt} s, stall {args.stall} N, "
          f"friction length {cfg.tendons.friction_length} m, {args.envs} envs")  # fmt: skip
    if args.effects:
        from jaxiil.reality.adapt_env import reality_env

        section = {"name": "blind_grasp", **arm_config.to_dict(cfg)}
        for fx in args.effects.split(";"):
            env = reality_env(section, fx, 0)
            first = np.array(
                blowups(env, env.default_params, args.envs, hold=args.hold, corners=args.corners)
            )
            hit = np.sort(first[first >= 0])
            print(f"  {fx:<24} blew up {len(hit):3d}/{args.envs}  first steps {hit[:8].tolist()}")
        return
    env = arm_env.make_env(cfg)
    for mu in (float(v) for v in args.friction.split(",")):
        params = env.default_params
        params = params.replace(tendon_friction=jnp.full_like(params.tendon_friction, mu))
        first = np.array(blowups(env, params, args.envs, hold=args.hold, corners=args.corners))
        hit = np.sort(first[first >= 0])
        print(f"  mu {mu:<5} blew up {len(hit):3d}/{args.envs}  first steps {hit[:8].tolist()}")


if __name__ == "__main__":
    main()
