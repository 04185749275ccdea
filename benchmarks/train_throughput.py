"""Throughput of the compiled training loop: env steps/s, gradient updates/s, and the share of
an iteration spent in simulation (collection) vs learning (gradient updates).

    python benchmarks/train_throughput.py [--env memory|point_mass] [--num-envs 64]
        [--steps 16] [--updates 16] [--batch 64] [--gru 64,64] [--mlp 64] [--iters 20] [--json]
    python benchmarks/train_throughput.py --config experiments/configs/cpu_iil.yaml [--stage iil]
        [--num-envs N] [--steps N] [--updates N] [--iters 3] [--json]

Without --config a toy task with the given sizes; with it, a training config as it is (the arm
task), the loop sizes overridden only where given.

The full iteration (`train_step`), collection alone (`collect_sequences`) and learning alone
(`update_many`) are each jitted and compiled first (compile time reported apart), then timed
over `--iters` calls with `block_until_ready`, Brax-benchmark style. Collection + learning
alone may not add up to the full iteration exactly (XLA fuses across the boundary).
"""

from __future__ import annotations

import argparse
import json
import time
from functools import partial


def _sizes(text: str) -> list[int]:
    return [int(v) for v in text.split(",") if v.strip()]


def _time(fn, state, iters):
    import jax

    t = time.perf_counter()
    compiled = jax.jit(fn).lower(state).compile()
    compile_s = time.perf_counter() - t
    out = compiled(state)
    jax.block_until_ready(out)  # one untimed run (allocations, caches)
    t = time.perf_counter()
    for _ in range(iters):
        out = compiled(state)
    jax.block_until_ready(out)
    return compile_s, (time.perf_counter() - t) / iters


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--config",
        default=None,
        metavar="CFG.yaml",
        help="benchmark a training config (e.g. the arm task) instead of a toy",
    )
    parser.add_argument(
        "--stage",
        default="exploration",
        choices=("exploration", "iil"),
        help="with --config: the stage (iil also runs the frozen reference)",
    )
    parser.add_argument("--env", default="memory", choices=("memory", "point_mass"))
    parser.add_argument("--num-envs", type=int, default=None, help="(toy default: 64)")
    parser.add_argument(
        "--steps", type=int, default=None, help="control steps per iteration (toy default: 16)"
    )
    parser.add_argument("--burn-in", type=int, default=8, help="toy only")
    parser.add_argument(
        "--updates", type=int, default=None, help="gradient updates per iteration (toy default: 16)"
    )
    parser.add_argument("--batch", type=int, default=64, help="toy only: sequences per update")
    parser.add_argument("--gru", type=_sizes, default=[64, 64], help="toy only: GRU sizes")
    parser.add_argument("--mlp", type=_sizes, default=[64], help="toy only: MLP hidden sizes")
    parser.add_argument("--iters", type=int, default=20, help="timed iterations")
    parser.add_argument("--json", action="store_true", help="print the result as JSON")
    args = parser.parse_args(argv)

    import jax

    from jaxiil.agents.config import config_from_dict, load_config, replace
    from jaxiil.agents.envs import make_env
    from jaxiil.agents.train import (
        collect_sequences,
        init_state,
        make_context,
        train_step,
        update_many,
        warmup_step,
    )

    loop = {
        k: v
        for k, v in (
            ("num_envs", args.num_envs),
            ("steps_per_iter", args.steps),
            ("updates_per_iter", args.updates),
        )
        if v is not None
    }
    if args.config:
        cfg = replace(load_config(args.config), loop={**loop, "progress": False})
    else:
        loop = {"num_envs": 64, "steps_per_iter": 16, "updates_per_iter": 16, **loop}
        cfg = config_from_dict(
            {
                "env": {"name": args.env},
                "network": {
                    "gru_sizes": args.gru,
                    "mlp_hidden": args.mlp,
                    "critic_gru_sizes": args.gru,
                    "critic_mlp_hidden": args.mlp,
                },
                "replay": {
                    "capacity": max(4 * loop["num_envs"], args.batch),
                    "burn_in": args.burn_in,
                },
                "sac": {"batch_size": args.batch},
                "loop": {**loop, "progress": False},
            }
        )
    n_envs, n_steps, n_updates = (
        cfg.loop.num_envs,
        cfg.loop.steps_per_iter,
        cfg.loop.updates_per_iter,
    )
    net = cfg.network
    env = make_env(cfg.env.name, cfg.env.kwargs)
    stage = args.stage if args.config else "exploration"
    ctx = make_context(cfg, env, stage)
    # the iil stage needs a frozen reference: a fresh actor stands in (same cost)
    reference = ctx.nets.init_actor(jax.random.key(2)) if stage == "iil" else None
    state = init_state(ctx, jax.random.key(0), reference)
    warm = jax.jit(partial(warmup_step, ctx))
    for _ in range(2):
        state, _ = warm(state)
    key = jax.random.key(1)
    full_c, full_t = _time(partial(train_step, ctx), state, args.iters)
    col_c, col_t = _time(lambda s: collect_sequences(ctx, s, key, "sample"), state, args.iters)
    upd_c, upd_t = _time(lambda s: update_many(ctx, s, key), state, args.iters)
    steps = n_envs * n_steps
    result = {
        "device": jax.devices()[0].device_kind,
        "platform": jax.default_backend(),
        "config": args.config,
        "stage": stage,
        "env": cfg.env.name,
        "num_envs": n_envs,
        "steps_per_iter": n_steps,
        "updates_per_iter": n_updates,
        "batch": cfg.sac.batch_size,
        "seq_len": cfg.seq_len,
        "gru": list(net.gru_sizes),
        "mlp": list(net.mlp_hidden),
        "compile_s": {"train_step": full_c, "collect": col_c, "update": upd_c},
        "iteration_s": full_t,
        "env_steps_per_s": steps / full_t,
        "updates_per_s": n_updates / full_t,
        "collect_s": col_t,
        "update_s": upd_t,
        "collect_share": col_t / (col_t + upd_t),
        "update_share": upd_t / (col_t + upd_t),
        "collect_only_env_steps_per_s": steps / col_t,
        "update_only_updates_per_s": n_updates / upd_t,
    }
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        print(
            f"device: {result['device']} ({result['platform']})   env: {cfg.env.name} "
            f"({stage})   envs {n_envs} x steps {n_steps}, {n_updates} updates of "
            f"{cfg.sac.batch_size} x {cfg.seq_len} steps, GRU {result['gru']}, "
            f"MLP {result['mlp']}"
        )
        rows = [
            ("", "compile s", "per iter ms", "env steps/s", "updates/s", "share"),
            (
                "full iteration",
                f"{full_c:.2f}",
                f"{1e3 * full_t:.2f}",
                f"{steps / full_t:.0f}",
                f"{n_updates / full_t:.1f}",
                "",
            ),
            (
                "collection only",
                f"{col_c:.2f}",
                f"{1e3 * col_t:.2f}",
                f"{steps / col_t:.0f}",
                "",
                f"{result['collect_share']:.0%}",
            ),
            (
                "learning only",
                f"{upd_c:.2f}",
                f"{1e3 * upd_t:.2f}",
                "",
                f"{n_updates / upd_t:.1f}",
                f"{result['update_share']:.0%}",
            ),
        ]
        for row in rows:
            print(f"{row[0]:<16}" + "".join(f"{c:>14}" for c in row[1:]))
    return result


if __name__ == "__main__":
    main()
