"""Throughput of the reality model and of the mapped reality model (what fine-tuning steps).

    python benchmarks/reality_throughput.py                  # B in 32, 256
    python benchmarks/reality_throughput.py --batches 32 --rounds 5 --json out.json
    python benchmarks/reality_throughput.py --config experiments/configs/arm_graspable.yaml

Each env is stepped the way the trainer steps it (`train.step_envs`: its `step_batch`, the rod
batch-minor on the fused kernel where it builds) and, beside it, as `jit(vmap(env.step))`, the
two alternately in each of `--rounds` rounds; the table gives the medians and the ratio of the
medians. Envs: the nominal arm, the reality model with every effect of the library at a
plausible magnitude (`adapt_command.REAL_ARM_EFFECTS`), and the same behind an untrained
observation mapper (one GRU layer of 32, as `jaxiil gap adapt` trains by default). The first
(compiling) call of each is timed apart.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import jax
import jax.numpy as jnp


def _envs(config: str | None):
    from jaxiil.agents.envs import make_env
    from jaxiil.reality import mapper as mp
    from jaxiil.reality.adapt_command import REAL_ARM_EFFECTS
    from jaxiil.reality.adapt_env import MappedEnv, reality_env

    base = {"name": "blind_grasp", **({"config": config} if config else {})}
    nominal = make_env(base["name"], {k: v for k, v in base.items() if k != "name"})
    real = reality_env(base, REAL_ARM_EFFECTS, 0)
    spec = mp.MapperSpec(real.observation_size, (32,))
    mapped = MappedEnv(real, spec, mp.init_params(spec, jax.random.key(0)))
    return {"nominal": nominal, "reality": real, "mapped reality": mapped}


def _once(fn, args) -> float:
    t = time.perf_counter()
    jax.block_until_ready(fn(*args))
    return time.perf_counter() - t


def run(batches: list[int], rounds: int, config: str | None) -> list[dict]:
    from jaxiil.agents import train

    rows = []
    for name, env in _envs(config).items():
        params = env.default_params
        for b in batches:
            keys = jax.random.split(jax.random.key(1), b)
            _, states = jax.vmap(env.reset, in_axes=(0, None))(keys, params)
            # the base moving and one tendon pulling: contact-free motion, the usual work
            actions = jnp.tile(jnp.array([0.6, -1.0, 0.5, 0.3]), (b, 1))
            fns = {
                "trainer": jax.jit(train.step_envs(env, "auto")),
                "vmap": jax.jit(jax.vmap(env.step, in_axes=(0, 0, 0, None))),
            }
            args = (keys, states, actions, params)
            compile_s = {k: _once(f, args) for k, f in fns.items()}
            times: dict[str, list[float]] = {k: [] for k in fns}
            for _ in range(rounds):
                for k, f in fns.items():
                    times[k].append(_once(f, args))
            med = {k: statistics.median(v) for k, v in times.items()}
            rows.append(
                {
                    "env": name,
                    "batch": b,
                    "compile_s": compile_s,
                    "step_s": med,
                    "env_steps_per_s": {k: b / v for k, v in med.items()},
                    "trainer_over_vmap": med["vmap"] / med["trainer"],
                    "rounds": rounds,
                }
            )
    return rows


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=(__doc__ or "").split("\n")[0])
    parser.add_argument("--batches", type=int, nargs="*", default=[32, 256])
    parser.add_argument("--rounds", type=int, default=3, help="alternating timings (medians)")
    parser.add_argument("--config", help="arm config YAML (default: the built-in defaults)")
    parser.add_argument("--json", help="write the results here as JSON")
    args = parser.parse_args(argv)
    rows = run(args.batches, args.rounds, args.config)
    dev = jax.devices()[0]
    print(f"device: {dev.platform} {dev.device_kind}; arm config: {args.config or 'defaults'}")
    print(f"{'env':>15} {'B':>5} {'trainer steps/s':>16} {'vmap steps/s':>13} {'ratio':>6}")
    for r in rows:
        sps = r["env_steps_per_s"]
        print(
            f"{r['env']:>15} {r['batch']:>5} {sps['trainer']:>16.1f} {sps['vmap']:>13.1f} "
            f"{r['trainer_over_vmap']:>6.1f}"
        )
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"device": f"{dev.platform} {dev.device_kind}", "rows": rows}, f, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
