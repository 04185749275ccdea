"""Throughput of the compiled training loop: env steps/s, gradient updates/s, and the share of
an iteration spent in simulation (collection) vs learning (gradient updates).

    python benchmarks/train_throughput.py --config experiments/configs/quick.yaml [--stage iil]
        [--num-envs N] [--steps N] [--updates N] [--iters 5] [--min-seconds 2] [--json]
    python benchmarks/train_throughput.py [--env memory|point_mass] [--num-envs 64]
        [--steps 16] [--updates 16] [--batch 64] [--gru 64,64] [--mlp 64] [--iters 20] [--json]

With --config, a training config as it is (the arm task of quick.yaml: the README's main job),
the loop sizes overridden only where given; without it, a toy task of the given sizes.

Timed, each compiled first (its compile time reported apart, Brax-benchmark style), then run
`--iters` times and at least `--min-seconds`, with `block_until_ready`:
- the full iteration: the program that `jaxiil train` runs (`iterate`, a training iteration);
- collection alone (`collect_sequences`: the envs and the policy's forward passes) and learning
  alone (`update_many`: the gradient updates), on the same state; the shares are theirs.
The three are timed `--repeats` times (default 3) in turn and the medians are reported; the JSON
also holds every timing (`runs`).
The env enters only through the env contract (docs/env_contract.md) and, where it has one, its
batched `step_batch` (what training uses; `--vmap-step` forces `jax.vmap(env.step)` to compare),
so a faster env changes the numbers, not the benchmark. `--env-kernel` picks the kernel of a
`step_batch` that takes one (the arm's: "auto", the default as in training, runs the fused CPU
kernel where it builds; "xla" forces the XLA path, for the side-by-side). Collection +
learning alone may not add up to the full iteration exactly (XLA fuses across the boundary).
"""

from __future__ import annotations

import argparse
import json
import time


def _sizes(text: str) -> list[int]:
    return [int(v) for v in text.split(",") if v.strip()]


def _compile(fn, *args):
    """`fn` lowered and compiled for `args`, and the seconds that took."""
    import jax

    t = time.perf_counter()
    compiled = jax.jit(fn).lower(*args).compile()
    return compiled, time.perf_counter() - t


def _time(compiled, args, iters: int, min_seconds: float) -> float:
    """Seconds per call of `compiled(*args)`: one untimed call, then at least `iters` calls and
    `min_seconds` (a faster env gets more calls, not noisier numbers)."""
    import jax

    jax.block_until_ready(compiled(*args))  # allocations, caches
    calls, t = 0, time.perf_counter()
    while calls < iters or time.perf_counter() - t < min_seconds:
        out = compiled(*args)
        calls += 1
        if calls >= iters:
            jax.block_until_ready(out)
    jax.block_until_ready(out)
    return (time.perf_counter() - t) / calls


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
        default=None,
        choices=("exploration", "iil"),
        help="with --config: the stage (default: the config's first; iil also runs the frozen "
        "reference where the config uses one)",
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
    parser.add_argument("--iters", type=int, default=20, help="timed iterations (at least)")
    parser.add_argument(
        "--min-seconds", type=float, default=2.0, help="time each program at least this long"
    )
    parser.add_argument(
        "--vmap-step",
        action="store_true",
        help="step the envs with jax.vmap(env.step) even where the env has a batched step_batch",
    )
    parser.add_argument(
        "--env-kernel",
        choices=("auto", "xla", "native"),
        default="auto",
        help="the kernel of the env's step_batch where it takes one (loop.env_kernel)",
    )
    parser.add_argument(
        "--repeats",
        type=int,
        default=3,
        help="time the three programs this many times, interleaved, and report the medians "
        "(the machines are shared: one timing can catch another job's burst)",
    )
    parser.add_argument("--json", action="store_true", help="print the result as JSON")
    args = parser.parse_args(argv)
    if args.repeats < 1:
        parser.error(f"--repeats must be at least 1, got {args.repeats}")

    import jax
    import numpy as np

    from jaxiil.agents import train
    from jaxiil.agents.config import config_from_dict, load_config, replace
    from jaxiil.agents.envs import make_env
    from jaxiil.agents.train import (
        collect_sequences,
        compiled,
        compiled_evaluation,
        init_state,
        update_many,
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
        cfg = replace(
            load_config(args.config),
            loop={**loop, "progress": False, "env_kernel": args.env_kernel},
        )
    else:
        loop = {"num_envs": 64, "steps_per_iter": 16, "updates_per_iter": 16, **loop}
        loop["env_kernel"] = args.env_kernel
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
    train.USE_STEP_BATCH = not args.vmap_step
    stepper = train.step_envs(env, cfg.loop.env_kernel)
    step_batch = getattr(env, "step_batch", None)
    if step_batch is None:  # the toys: no batched step (and None == None must not match below)
        env_step = "vmap"
    elif stepper == step_batch:
        env_step = "step_batch"
    elif getattr(stepper, "func", None) == step_batch:
        from jaxiil.arm.env import resolve_kernel  # the only env whose step_batch takes one

        env_step = f"step_batch({resolve_kernel(stepper.keywords['kernel'])})"
    else:
        env_step = "vmap"
    stage = (args.stage or cfg.stages[0]) if args.config else "exploration"
    ctx, fns = compiled(cfg, env, stage)
    # the iil stage needs a frozen reference: a fresh actor stands in (same cost)
    reference = ctx.nets.init_actor(jax.random.key(2)) if ctx.uses_reference else None
    state = jax.device_put(init_state(ctx, jax.random.key(0), reference), jax.devices()[0])
    learn, warm = (np.asarray(False), np.asarray(True)), (np.asarray(True), np.asarray(False))
    # the program training runs, compiled once and used for the warm-up and the timing
    t = time.perf_counter()
    iterate = fns["iterate"].lower(state, *learn).compile()
    full_c = time.perf_counter() - t
    for _ in range(2):  # a buffer to sample from
        state, _ = iterate(state, *warm)
    t = time.perf_counter()
    jax.block_until_ready(compiled_evaluation(cfg, env)(state.learner.actor_params, state.key))
    eval_s = time.perf_counter() - t  # compile and one evaluation
    key = jax.random.key(1)
    collect, col_c = _compile(lambda s: collect_sequences(ctx, s, key, "sample"), state)
    update, upd_c = _compile(lambda s: update_many(ctx, s, key), state)
    # interleaved, so a burst of another job's load falls on all three alike, not on one
    runs = {"iteration_s": [], "collect_s": [], "update_s": []}
    for _ in range(args.repeats):
        runs["iteration_s"].append(_time(iterate, (state, *learn), args.iters, args.min_seconds))
        runs["collect_s"].append(_time(collect, (state,), args.iters, args.min_seconds))
        runs["update_s"].append(_time(update, (state,), args.iters, args.min_seconds))
    full_t, col_t, upd_t = (float(np.median(runs[k])) for k in runs)
    steps = n_envs * n_steps
    result = {
        "device": jax.devices()[0].device_kind,
        "platform": jax.default_backend(),
        "config": args.config,
        "stage": stage,
        "uses_reference": ctx.uses_reference,
        "env": cfg.env.name,
        "env_step": env_step,
        "num_envs": n_envs,
        "steps_per_iter": n_steps,
        "updates_per_iter": n_updates,
        "batch": cfg.sac.batch_size,
        "seq_len": cfg.seq_len,
        "gru": list(net.gru_sizes),
        "mlp": list(net.mlp_hidden),
        "compile_s": {
            "iteration": full_c,
            "evaluation_with_one_run": eval_s,
            "collect_only": col_c,
            "update_only": upd_c,
        },
        "iteration_s": full_t,
        "env_steps_per_s": steps / full_t,
        "updates_per_s": n_updates / full_t,
        "collect_s": col_t,
        "update_s": upd_t,
        "collect_share": col_t / (col_t + upd_t),
        "update_share": upd_t / (col_t + upd_t),
        "collect_only_env_steps_per_s": steps / col_t,
        "update_only_updates_per_s": n_updates / upd_t if n_updates else 0.0,
        "repeats": args.repeats,
        "runs": runs,  # every timing; the figures above are their medians
    }
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        print(
            f"device: {result['device']} ({result['platform']})   env: {cfg.env.name} "
            f"({stage}{', with reference' if ctx.uses_reference else ''}; {env_step})   "
            f"envs {n_envs} x "
            f"steps {n_steps}, {n_updates} updates of {cfg.sac.batch_size} x {cfg.seq_len} "
            f"steps, GRU {result['gru']}, MLP {result['mlp']}"
        )
        print(
            f"evaluation (compile + one run of {cfg.loop.eval_envs} x {cfg.loop.eval_steps} "
            f"steps): {eval_s:.1f} s"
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
                f"{result['update_only_updates_per_s']:.1f}",
                f"{result['update_share']:.0%}",
            ),
        ]
        for row in rows:
            print(f"{row[0]:<16}" + "".join(f"{c:>14}" for c in row[1:]))
    return result


if __name__ == "__main__":
    main()
