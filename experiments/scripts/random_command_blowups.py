"""How often random commands blow up an arm design, by channel friction, stall tension and step.

    python experiments/scripts/random_command_blowups.py [--config experiments/configs/arm_graspable.yaml]
        [--friction 0,0.15,0.4] [--stall 0] [--dt 2e-4] [--friction-length 5e-4] [--envs 32]

Every env holds a uniform random command for 5 control steps (tendons in [-1, 1], base in
[-0.3, 0.3]) for one episode, from the same keys and commands for every setting; printed: how
many envs blew up and when. This is what separates a model's instability from a policy's.
"""

from __future__ import annotations

import argparse
import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from jaxiil.arm import config as arm_config
from jaxiil.arm import env as arm_env


def blowups(cfg, friction: float, envs: int, seed: int = 0) -> list[int]:
    """The control step at which each env first blew up (-1: never)."""
    env = arm_env.make_env(cfg)
    p = jax.tree.map(lambda a: jnp.broadcast_to(a, (envs, *a.shape)), env.default_params)
    p = p.replace(tendon_friction=jnp.full_like(p.tendon_friction, friction))
    keys = jax.random.split(jax.random.key(seed), envs)
    _, state = jax.jit(jax.vmap(env.reset))(keys, p)
    step = jax.jit(jax.vmap(env.step))
    rng = np.random.default_rng(seed)
    first = np.full(envs, -1)
    for t in range(int(env.config.task.episode_steps)):
        if t % 5 == 0:
            act = rng.uniform(-1, 1, (envs, 4))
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
    for mu in (float(v) for v in args.friction.split(",")):
        first = np.array(blowups(cfg, mu, args.envs))
        hit = np.sort(first[first >= 0])
        print(f"  mu {mu:<5} blew up {len(hit):3d}/{args.envs}  first steps {hit[:8].tolist()}")


if __name__ == "__main__":
    main()
