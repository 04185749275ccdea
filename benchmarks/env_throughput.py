"""Throughput of the blind-grasp env: control steps per second at several batch sizes.

    python benchmarks/env_throughput.py                 # B in 1, 256, 1024, 4096
    python benchmarks/env_throughput.py --quick         # B in 1, 8, 32 (a minute on 2 cores)
    python benchmarks/env_throughput.py --json out.json
    python benchmarks/env_throughput.py --batches 1024 --no-parts --no-vmap --rounds 5

Brax-style: every measured function is compiled with `jaxiil.xla_options`
(512-bit vectors on AVX-512), the first (compiling) call of each is timed apart from the
measured ones, every result is `block_until_ready`-ed, and the device kind is printed. The
env is measured the way the trainer runs it, `jit(env.step_batch)` (the substeps batch-minor:
env axis last), and, unless `--no-vmap`, as `jit(vmap(env.step))` (the gymnax path, the
same numbers in the env-first layout), for the speed-up between the two. Besides the whole
control step, the parts of its substeps are timed on their own, batch-minor as the step runs
them, at the same batch size and the same number of substeps a control step makes:

- rod: the bare rod: `rod.advance` without obstacles or tendons (internal forces, gravity,
  damping, integration), timed alternately with the whole step `--rounds` times; its
  env-substeps/s and the ratio env / bare rod (the median of the rounds' ratios) are the
  issue's floor (at least 50 % at B = 1024);
- contact: the rod's substep with the object and the ground, minus `rod` (the env passes the
  ground's push as a load, at the same cost);
- tendons: both tendons' path lengths, tensions and loads, as the env computes them;
- object: the object's ground contact and rigid-body update;
- sensors: observation and the privileged samples (coverage, wrap), per env (vmapped: they
  run once a sample, not every substep);

and their share of the whole step is reported (the rest is the glue: base, servo, rewards,
auto-reset, the scans, the layout changes). Parts timed alone miss what they cost in situ
(fusion with their neighbours, memory traffic), so the shares are a guide, not a budget.

With `--kernel both` (the default where the fused CPU kernels build) the env and the bare rod
are each timed on both kernels, all four alternately in every round: the env's XLA path and
`step_batch(kernel="native")` (jaxiil.arm.native), the bare rod's XLA scan and
`jaxiil.rod.native.advance`; the floor is then reported for each kernel (env / bare rod on the
same kernel, the median of the rounds' ratios), with the native env's speed-up over the XLA
env. The part shares are the XLA path's.
"""

from __future__ import annotations

import argparse
import functools
import json
import sys
import time

import jax
import jax.numpy as jnp

from jaxiil import rod
from jaxiil.arm import config as arm_config
from jaxiil.arm import coverage, imu, interaction, objects, tendons
from jaxiil.arm import env as arm_env
from jaxiil.arm import native as arm_native
from jaxiil.rod import native as rod_native
from jaxiil.xla_options import fast_jit


def _timed(fn, *args, repeats):
    t0 = time.perf_counter()
    jax.block_until_ready(fn(*args))
    compile_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    for _ in range(repeats):
        out = fn(*args)
    jax.block_until_ready(out)
    return compile_s, (time.perf_counter() - t0) / repeats


def _parts(env, params, substeps, samples):
    """Functions each doing one control step's worth of one part of the substeps.

    The substep parts take batch-minor states and params (env axis last: the layout
    `step_batch` runs them in); `sensors` takes one env's state (it is vmapped).
    """

    def rod_scene(state, **obstacles):
        rp = arm_env._rod_params(params, state.drawn)
        return rod.Scene(
            params=rp, dt=jnp.asarray(env.dt), base=rod.base_at_rest(state.rod), **obstacles
        )

    def rod_only(state):
        return rod.advance(rod_scene(state), state.rod, substeps)[0].x

    def rod_only_native(state):
        return rod_native.advance(rod_scene(state), state.rod, substeps)[0].x

    def rod_contact(state):
        ground = arm_env._shared_minor(arm_env._ground())
        scene = rod_scene(
            state,
            cylinders=arm_env._cylinders(state.body, state.obj),
            planes=ground,
            contact=params.contact,
        )
        return rod.advance(scene, state.rod, substeps)[0].x

    def tendon_part(state):
        def body(acc, _):
            # what the env runs each substep, on the rod's midpoint configuration
            friction = tendons.Friction(
                mu=params.tendon_friction,
                length=params.tendon_friction_length,
                channel=state.channel,
            )
            _, f, t, _ = tendons.drive(
                state.rod,
                params.tendon_offsets,
                params.tendon_anchors,
                state.base.position,
                params.base_directors,
                params.tendon_rest_length,
                acc,
                state.drawn.tendon_stiffness,
                friction,
                params.tendon_stall_tension,
            )
            return acc + 1e-9 * (jnp.sum(f, axis=(0, 1)) + jnp.sum(t, axis=(0, 1))), None

        return jax.lax.scan(body, jnp.zeros_like(state.spool), None, length=substeps)[0]

    def object_part(state):
        def body(obj, _):
            mid = objects.half_kinematic(obj, 0.5 * env.dt)
            f, t = objects.ground_wrench(state.body, mid, env.dt)
            obj = objects.dynamic(state.body, mid, f, t, params.gravity, env.dt)
            return objects.half_kinematic(obj, 0.5 * env.dt), None

        return jax.lax.scan(body, state.obj, None, length=substeps)[0].position

    def sensor_part(state):
        p = jax.tree.map(lambda a: a[..., 0], params)  # one env's params

        def body(acc, _):
            origin, size = env._grid(p)
            visited, new = coverage.visit(
                jnp.zeros(env.config.coverage.cells**2, bool),
                state.rod.x[:2],
                origin,
                size,
                env.config.coverage.cells,
            )
            return acc + new + jnp.sum(visited), None

        s = jax.lax.scan(body, jnp.zeros((), jnp.int32), None, length=samples)[0]
        w = interaction.wrap_angle(
            state.rod.x, state.obj.position, jnp.array([0.0, 0.0, 1.0]), 0.06, 0.1
        )
        return s + w + jnp.sum(imu.observation(state.rod, env.imu_elements))

    return {
        "rod": rod_only,
        "rod native": rod_only_native,
        "rod+contact": rod_contact,
        "tendons": tendon_part,
        "object": object_part,
        "sensors": sensor_part,
    }


def _median(xs):
    xs = sorted(xs)
    return xs[len(xs) // 2] if len(xs) % 2 else 0.5 * (xs[len(xs) // 2 - 1] + xs[len(xs) // 2])


def run(batches, repeats, cfg, parts=True, rounds=3, vmap_too=True, native=True):
    env = arm_env.make_env(cfg)
    params = env.default_params
    # shared params with a trailing axis of one, as step_batch broadcasts them
    params_minor = arm_env._shared_minor(params)
    task = cfg.task
    part_fns = _parts(env, params_minor, task.substeps, task.samples_per_step)
    bare = fast_jit(part_fns.pop("rod"))
    bare_native = fast_jit(part_fns.pop("rod native"))
    sensors = part_fns.pop("sensors")
    rows = []
    for b in batches:
        keys = jax.random.split(jax.random.PRNGKey(0), b)
        _, states = jax.jit(jax.vmap(env.reset, in_axes=(0, None)))(keys, params)
        states_minor = arm_env._to_minor(states)
        actions = jax.random.uniform(jax.random.PRNGKey(1), (b, 4), minval=-1.0, maxval=1.0)
        batch_step = fast_jit(env.step_batch)
        native_step = fast_jit(functools.partial(env.step_batch, kernel="native"))
        vmap_step = fast_jit(jax.vmap(env.step, in_axes=(0, 0, 0, None)))

        def whole(s, keys=keys, actions=actions, batch_step=batch_step):
            return batch_step(keys, s, actions, params)[0]

        def whole_vmap(s, keys=keys, actions=actions, vmap_step=vmap_step):
            return vmap_step(keys, s, actions, params)[0]

        def whole_native(s, keys=keys, actions=actions, native_step=native_step):
            return native_step(keys, s, actions, params)[0]

        # the whole step and the bare rod alternately, `rounds` times: the floor is their ratio
        # measured side by side, and the medians resist the shared machine's noise
        compile_s, _ = _timed(whole, states, repeats=1)
        bare_compile_s, _ = _timed(bare, states_minor, repeats=1)
        vmap_compile_s = _timed(whole_vmap, states, repeats=1)[0] if vmap_too else float("nan")
        nan = float("nan")
        native_compile_s = _timed(whole_native, states, repeats=1)[0] if native else nan
        if native:
            _timed(bare_native, states_minor, repeats=1)
        step_times, bare_times, vmap_times, nat_times, nat_bare_times = [], [], [], [], []
        for _ in range(rounds):
            step_times.append(_timed(whole, states, repeats=repeats)[1])
            bare_times.append(_timed(bare, states_minor, repeats=repeats)[1])
            if native:
                nat_times.append(_timed(whole_native, states, repeats=repeats)[1])
                nat_bare_times.append(_timed(bare_native, states_minor, repeats=repeats)[1])
            if vmap_too:
                vmap_times.append(_timed(whole_vmap, states, repeats=repeats)[1])
        step_s, bare_s = _median(step_times), _median(bare_times)
        ratio = _median([r / s for r, s in zip(bare_times, step_times, strict=True)])
        per_s = b * task.substeps
        if native:
            nat_s, nat_bare_s = _median(nat_times), _median(nat_bare_times)
            native_row = {
                "compile_s": native_compile_s,
                "step_s": nat_s,
                "substeps_per_s": per_s / nat_s,
                "bare_rod_substeps_per_s": per_s / nat_bare_s,
                "env_over_bare_rod": _median(
                    [r / s for r, s in zip(nat_bare_times, nat_times, strict=True)]
                ),
                "env_native_over_xla": _median(
                    [x / s for x, s in zip(step_times, nat_times, strict=True)]
                ),
                "bare_rod_native_over_xla": _median(
                    [x / s for x, s in zip(bare_times, nat_bare_times, strict=True)]
                ),
            }
        else:
            native_row = None
        speedup = (
            _median([v / s for v, s in zip(vmap_times, step_times, strict=True)])
            if vmap_too
            else float("nan")
        )
        shares = dict.fromkeys(("rod", "contact", "tendons", "object", "sensors"), float("nan"))
        shares["rod"] = bare_s / step_s
        if parts:
            times = {"rod": bare_s}
            for name, fn in part_fns.items():
                _, times[name] = _timed(fast_jit(fn), states_minor, repeats=repeats)
            _, times["sensors"] = _timed(fast_jit(jax.vmap(sensors)), states, repeats=repeats)
            contact = max(times["rod+contact"] - times["rod"], 0.0)
            shares = {
                "rod": times["rod"] / step_s,
                "contact": contact / step_s,
                "tendons": times["tendons"] / step_s,
                "object": times["object"] / step_s,
                "sensors": times["sensors"] / step_s,
            }
        rows.append(
            {
                "batch": b,
                "compile_s": compile_s,
                "step_s": step_s,
                "control_steps_per_s": b / step_s,
                "substeps_per_s": b * task.substeps / step_s,
                "bare_rod_compile_s": bare_compile_s,
                "bare_rod_substeps_per_s": b * task.substeps / bare_s,
                "env_over_bare_rod": ratio,
                "vmap_compile_s": vmap_compile_s,
                "vmap_substeps_per_s": (
                    b * task.substeps / _median(vmap_times) if vmap_too else float("nan")
                ),
                "batch_over_vmap": speedup,
                "rounds": rounds,
                "share": shares,
                "native": native_row,
            }
        )
    return rows


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="small batches (1, 8, 32)")
    parser.add_argument("--batches", type=int, nargs="*", help="batch sizes to measure")
    parser.add_argument("--repeats", type=int, default=2, help="timed calls per measurement")
    parser.add_argument(
        "--rounds", type=int, default=3, help="alternating env/bare-rod timings (medians)"
    )
    parser.add_argument("--config", help="arm config YAML (default: the built-in defaults)")
    parser.add_argument("--json", help="write the results here as JSON")
    parser.add_argument(
        "--no-parts", action="store_true", help="time the whole step only (no part shares)"
    )
    parser.add_argument(
        "--no-vmap", action="store_true", help="do not time jit(vmap(env.step)) beside it"
    )
    parser.add_argument(
        "--kernel",
        choices=("xla", "both"),
        default="both",
        help="time the XLA path only, or beside it the fused CPU kernels (env and bare rod; "
        "default, where they build)",
    )
    args = parser.parse_args(argv)
    native = args.kernel == "both"
    if native and not (arm_native.available() and rod_native.available()):
        reason = arm_native.unavailable_reason() or rod_native.unavailable_reason()
        print(f"fused kernels unavailable ({reason}): timing XLA only", file=sys.stderr)
        native = False
    batches = args.batches or ([1, 8, 32] if args.quick else [1, 256, 1024, 4096])
    cfg = arm_config.load(args.config) if args.config else arm_config.ArmEnvConfig()
    device = jax.devices()[0]
    rows = run(
        batches,
        args.repeats,
        cfg,
        parts=not args.no_parts,
        rounds=args.rounds,
        vmap_too=not args.no_vmap,
        native=native,
    )
    print(
        f"device: {device.platform} {device.device_kind}  control {cfg.task.control_hz} Hz, "
        f"{cfg.task.substeps} substeps of {cfg.task.dt} s, n_elem {cfg.arm.n_elem}"
    )
    print(
        f"{'B':>6} {'compile s':>10} {'step s':>9} {'ctrl steps/s':>13} {'substeps/s':>12} "
        f"{'bare rod/s':>11} {'env/bare':>9} {'vmap/s':>9} {'x vmap':>7} "
        f"{'rod':>5} {'contact':>8} {'tendons':>8} {'object':>7} {'sensors':>8}"
    )
    for r in rows:
        s = r["share"]
        print(
            f"{r['batch']:>6} {r['compile_s']:>10.1f} {r['step_s']:>9.3f} "
            f"{r['control_steps_per_s']:>13.1f} {r['substeps_per_s']:>12.3g} "
            f"{r['bare_rod_substeps_per_s']:>11.3g} {r['env_over_bare_rod']:>9.0%} "
            f"{r['vmap_substeps_per_s']:>9.3g} {r['batch_over_vmap']:>7.2f} "
            f"{s['rod']:>5.0%} {s['contact']:>8.0%} {s['tendons']:>8.0%} {s['object']:>7.0%} "
            f"{s['sensors']:>8.0%}"
        )
    if native:
        print(
            f"\nmedians of {args.rounds} rounds, all four timed alternately; env-substeps/s "
            f"(floor: env / bare rod on the same kernel, >= 50 % at B = 1024)"
        )
        print(
            f"{'B':>6} {'env native':>11} {'env XLA':>9} {'rod native':>11} {'rod XLA':>9} "
            f"{'floor native':>13} {'floor XLA':>10} {'env nat/XLA':>12} {'rod nat/XLA':>12} "
            f"{'compile s':>10}"
        )
        for r in rows:
            nr = r["native"]
            print(
                f"{r['batch']:>6} {nr['substeps_per_s']:>11.3g} {r['substeps_per_s']:>9.3g} "
                f"{nr['bare_rod_substeps_per_s']:>11.3g} {r['bare_rod_substeps_per_s']:>9.3g} "
                f"{nr['env_over_bare_rod']:>13.0%} {r['env_over_bare_rod']:>10.0%} "
                f"{nr['env_native_over_xla']:>12.2f} {nr['bare_rod_native_over_xla']:>12.2f} "
                f"{nr['compile_s']:>10.1f}"
            )
    if args.json:
        with open(args.json, "w") as f:
            json.dump(
                {
                    "device": f"{device.platform} {device.device_kind}",
                    "config": arm_config.to_dict(cfg),
                    "rows": rows,
                },
                f,
                indent=2,
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
