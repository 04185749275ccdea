"""Throughput of the compiled training loop on a toy task: env steps/s, gradient updates/s, and
the share of an iteration spent collecting vs learning.

    python benchmarks/train_throughput.py [--env memory|point_mass] [--num-envs 64]
        [--steps 16] [--updates 16] [--batch 64] [--gru 64,64] [--mlp 64] [--iters 20] [--json]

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
    parser.add_argument("--env", default="memory", choices=("memory", "point_mass"))
    parser.add_argument("--num-envs", type=int, default=64)
    parser.add_argument("--steps", type=int, default=16, help="control steps per iteration")
    parser.add_argument("--burn-in", type=int, default=8)
    parser.add_argument("--updates", type=int, default=16, help="gradient updates per iteration")
    parser.add_argument("--batch", type=int, default=64, help="sequences per update")
    parser.add_argument("--gru", type=_sizes, default=[64, 64], help="GRU sizes, e.g. 256,256")
    parser.add_argument("--mlp", type=_sizes, default=[64], help="MLP hidden sizes")
    parser.add_argument("--iters", type=int, default=20, help="timed iterations")
    parser.add_argument("--json", action="store_true", help="print the result as JSON")
    args = parser.parse_args(argv)

    import jax

    from jaxiil.agents.config import config_from_dict
    from jaxiil.agents.envs import make_env
    from jaxiil.agents.train import (
        collect_sequences,
        init_state,
        make_context,
        train_step,
        update_many,
        warmup_step,
    )

    cfg = config_from_dict(
        {
            "env": {"name": args.env},
            "network": {
                "gru_sizes": args.gru,
                "mlp_hidden": args.mlp,
                "critic_gru_sizes": args.gru,
                "critic_mlp_hidden": args.mlp,
            },
            "replay": {"capacity": max(4 * args.num_envs, args.batch), "burn_in": args.burn_in},
            "sac": {"batch_size": args.batch},
            "loop": {
                "num_envs": args.num_envs,
                "steps_per_iter": args.steps,
                "updates_per_iter": args.updates,
                "progress": False,
            },
        }
    )
    env = make_env(cfg.env.name, cfg.env.kwargs)
    ctx = make_context(cfg, env, "exploration")
    state = init_state(ctx, jax.random.key(0))
    warm = jax.jit(partial(warmup_step, ctx))
    for _ in range(2):
        state, _ = warm(state)
    key = jax.random.key(1)
    full_c, full_t = _time(partial(train_step, ctx), state, args.iters)
    col_c, col_t = _time(lambda s: collect_sequences(ctx, s, key, "sample"), state, args.iters)
    upd_c, upd_t = _time(lambda s: update_many(ctx, s, key), state, args.iters)
    steps = args.num_envs * args.steps
    result = {
        "device": jax.devices()[0].device_kind,
        "platform": jax.default_backend(),
        "env": args.env,
        "num_envs": args.num_envs,
        "steps_per_iter": args.steps,
        "updates_per_iter": args.updates,
        "batch": args.batch,
        "seq_len": cfg.seq_len,
        "gru": args.gru,
        "mlp": args.mlp,
        "compile_s": {"train_step": full_c, "collect": col_c, "update": upd_c},
        "iteration_s": full_t,
        "env_steps_per_s": steps / full_t,
        "updates_per_s": args.updates / full_t,
        "collect_s": col_t,
        "update_s": upd_t,
        "collect_share": col_t / (col_t + upd_t),
        "update_share": upd_t / (col_t + upd_t),
        "collect_only_env_steps_per_s": steps / col_t,
        "update_only_updates_per_s": args.updates / upd_t,
    }
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        print(
            f"device: {result['device']} ({result['platform']})   env: {args.env}   "
            f"envs {args.num_envs} x steps {args.steps}, {args.updates} updates of "
            f"{args.batch} x {cfg.seq_len} steps, GRU {args.gru}, MLP {args.mlp}"
        )
        rows = [
            ("", "compile s", "per iter ms", "env steps/s", "updates/s", "share"),
            (
                "full iteration",
                f"{full_c:.2f}",
                f"{1e3 * full_t:.2f}",
                f"{steps / full_t:.0f}",
                f"{args.updates / full_t:.1f}",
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
                f"{args.updates / upd_t:.1f}",
                f"{result['update_share']:.0%}",
            ),
        ]
        for row in rows:
            print(f"{row[0]:<16}" + "".join(f"{c:>14}" for c in row[1:]))
    return result


if __name__ == "__main__":
    main()
