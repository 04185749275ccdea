"""Which reality-model effect makes a policy's arm blow up? Each effect alone, one policy.

    python experiments/scripts/effect_blowups.py --run /work/runs/s6/x1-s1 [--episodes 64]
        [--effects imu_misalignment=5,tendon_friction=0.15,...] [--dt 5e-5]

For each effect (default: every effect of `jaxiil gap adapt`'s REAL_ARM_EFFECTS, one at a time)
the run's IIP acts deterministically in the reality model with that effect alone, one episode
in each of N envs from the same reset keys; printed: blow-ups (a blown-up env is truncated and
restarted, so an episode may count several), success and encounter.
"""

from __future__ import annotations

import argparse
import time

import jax

from jaxiil.agents.checkpoint import restore_actor
from jaxiil.agents.config import config_to_dict
from jaxiil.reality import adapt_measure, finetune
from jaxiil.reality.adapt_command import REAL_ARM_EFFECTS
from jaxiil.reality.adapt_env import reality_env


def main() -> None:
    parser = argparse.ArgumentParser(description=(__doc__ or "").split("\n")[0])
    parser.add_argument("--run", required=True, help="a `jaxiil train` run (its iil stage)")
    parser.add_argument("--episodes", type=int, default=64)
    parser.add_argument("--effects", default=REAL_ARM_EFFECTS, help="NAME=VALUE,... (each alone)")
    parser.add_argument("--seed", type=int, default=2, help="the placements' key")
    parser.add_argument("--dt", type=float, default=None, help="the reality model's step (s)")
    args = parser.parse_args()
    cfg = finetune.load_run_config(args.run)
    actor, step = restore_actor(f"{args.run}/iil/checkpoints")
    base = config_to_dict(cfg.env)
    if args.dt is not None:  # as `gap adapt --reality-dt`
        base = {**base, "task": dict(base.get("task") or {}, dt=args.dt)}
    print(f"{args.run} (iil step {step}), {args.episodes} episodes an effect")
    for fx in args.effects.split(","):
        t = time.time()
        env = reality_env(base, fx, 0)
        m = adapt_measure.measure(cfg, "iil", env, actor, jax.random.key(args.seed), args.episodes)
        print(
            f"{fx:28s} blow-ups {m['blowups']:4.0f}  success {m['success']:.3f}  "
            f"encounter {m['encounter']:.2f}  ({time.time() - t:.0f} s)",
            flush=True,
        )


if __name__ == "__main__":
    main()
