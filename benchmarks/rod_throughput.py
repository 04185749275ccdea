"""Rod throughput: env-substeps per second of jaxiil against PyElastica, side by side.

    python benchmarks/rod_throughput.py            # the full table (several minutes)
    python benchmarks/rod_throughput.py --quick    # under a minute
    python benchmarks/rod_throughput.py --json     # one JSON object with a `rows` list

The rod is the reference arm (issue 2): L = 0.30 m, r = 12 mm, rho = 1100 kg/m^3, E = 1 MPa,
G = E/3, hanging under gravity from a clamp, damped (nu = 2/s), at dt = 1e-4 s (n_elem = 100
is unstable at that dt, so it runs at 5e-5 s; PyElastica likewise), optionally touching a
fixed vertical cylinder. jaxiil runs on a batch-minor stack of B rods whose stiffness differs
by a few per cent (so nothing constant-folds), with two kernels, one after the other at each
size, in the same run:

- `xla`: `jit(jaxiil.rod.advance)`, the JAX scan compiled by XLA (with `jaxiil.xla_options`:
  512-bit vectors on AVX-512), the batch sharded over the host's devices;
- `native`: `jit(jaxiil.rod.native.advance)`, the same substeps as one fused C++ kernel, the
  batch's blocks of 16 envs shared between the cores (CPU only, where a compiler builds it).

The compile run is timed separately and dropped, and each figure is the median of `--repeats`
runs. PyElastica runs one rod in one process, its usual use. In `--json` each row also names
its `kernel` (null for PyElastica).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time


def _parse() -> argparse.Namespace:
    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("--quick", action="store_true", help="a short run (under a minute)")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    p.add_argument(
        "--devices",
        type=int,
        default=os.cpu_count() or 1,
        help="host devices to shard the batch over (default: one per core)",
    )
    p.add_argument("--repeats", type=int, default=5, help="timed runs per measurement (median)")
    p.add_argument("--substeps", type=int, default=500, help="substeps per timed run")
    p.add_argument(
        "--batches", type=int, nargs="+", help="batch sizes (default 1 64 256 1024 4096)"
    )
    p.add_argument("--n-elem", type=int, nargs="+", help="element counts (default 10 20 50 100)")
    p.add_argument("--no-pyelastica", action="store_true", help="skip the PyElastica baseline")
    p.add_argument(
        "--kernel",
        choices=("xla", "native", "both"),
        default="both",
        help="jaxiil's kernel: the JAX scan compiled by XLA, the fused CPU kernel "
        "(jaxiil.rod.native), or both side by side (default; native only where it builds)",
    )
    p.add_argument(
        "--profile",
        action="store_true",
        help="also print XLA's flop and byte counts per env-substep (n_elem 20, "
        "with contact) against the measured rate and the processor's peak",
    )
    return p.parse_args()


ARGS = _parse() if __name__ == "__main__" else None
if ARGS is not None and ARGS.devices > 1:
    # must happen before JAX starts: one XLA host device per core, the batch split between them
    os.environ["XLA_FLAGS"] = (
        os.environ.get("XLA_FLAGS", "") + f" --xla_force_host_platform_device_count={ARGS.devices}"
    )

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from jax.sharding import Mesh, NamedSharding  # noqa: E402
from jax.sharding import PartitionSpec as P  # noqa: E402

from jaxiil.rod import (  # noqa: E402
    Cylinders,
    Scene,
    advance,
    base_at_rest,
    default_contact,
    native,
    pyelastica_ref,
    stack_trees,
    straight_rod,
)
from jaxiil.xla_options import fast_jit  # noqa: E402

L, R, RHO, E = 0.30, 0.012, 1100.0, 1.0e6
NU = 2.0
CYLINDER = {"center": (0.03, 0.0, -0.2), "axis": (0.0, 0.0, 1.0), "radius": 0.03, "length": 0.2}


def dt_for(n_elem: int) -> float:
    return 1e-4 if n_elem <= 50 else 5e-5


def machine() -> str:
    dev = jax.devices()[0]
    if dev.platform != "cpu":
        return f"{dev.device_kind} x{jax.device_count()}"
    name = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    name = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return f"{name} ({os.cpu_count()} cores, {jax.device_count()} XLA host devices)"


def jaxiil_scene(n_elem: int, batch: int, contact: bool):
    """B rods batch-minor: eight distinct stiffnesses, tiled (building is not timed)."""
    scenes, states = [], []
    for i in range(min(batch, 8)):
        e = E * (1.0 + 0.05 * np.sin(i))
        params, state = straight_rod(n_elem, L, R, RHO, e, e / 3, damping=NU)
        scene = Scene(params=params, dt=jnp.asarray(dt_for(n_elem)), base=base_at_rest(state))
        if contact:
            cyl = Cylinders(
                center=jnp.asarray(CYLINDER["center"]).reshape(3, 1),
                axis=jnp.asarray(CYLINDER["axis"]).reshape(3, 1),
                radius=jnp.asarray([CYLINDER["radius"]]),
                half_length=jnp.asarray([CYLINDER["length"] / 2]),
                friction=jnp.asarray([0.5]),
                velocity=jnp.zeros((3, 1)),
                omega=jnp.zeros((3, 1)),
            )
            scene = scene.replace(cylinders=cyl, contact=default_contact())
        scenes.append(scene)
        states.append(state)
    reps = -(-batch // len(scenes))

    def tile(tree):
        stacked = stack_trees(tree)
        return jax.tree.map(
            lambda a: np.tile(np.asarray(a), (1,) * (a.ndim - 1) + (reps,))[..., :batch], stacked
        )

    return tile(scenes), tile(states)


def shard(tree, n_dev: int, batch: int):
    if n_dev <= 1 or batch % n_dev:
        return tree
    mesh = Mesh(np.array(jax.devices()[:n_dev]), ("env",))

    def put(a):
        return jax.device_put(a, NamedSharding(mesh, P(*([None] * (a.ndim - 1)), "env")))

    return jax.tree.map(put, tree)


def bench_jaxiil(n_elem, batch, contact, substeps, repeats, n_dev, kernel="xla"):
    scene, state = jaxiil_scene(n_elem, batch, contact)
    if kernel == "native":
        # one call on one device; the kernel shares its blocks of envs between the cores
        run = jax.jit(lambda sc, st: native.advance(sc, st, substeps)[0])
    else:
        scene, state = shard(scene, n_dev, batch), shard(state, n_dev, batch)
        run = fast_jit(lambda sc, st: advance(sc, st, substeps)[0])
    t0 = time.perf_counter()
    state = jax.block_until_ready(run(scene, state))
    compile_s = time.perf_counter() - t0
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        state = jax.block_until_ready(run(scene, state))
        times.append(time.perf_counter() - t0)
    assert not bool(jnp.any(state.blown_up)), "benchmark rod blew up"
    return batch * substeps / float(np.median(times)), compile_s


def bench_pyelastica(n_elem, contact, substeps, repeats):
    cyl = None
    if contact:
        cyl = dict(CYLINDER, k=2e5 * L / n_elem, nu=100.0 * L / n_elem)
    ref = pyelastica_ref.ReferenceRod(
        n_elem, L, R, RHO, E, E / 3, damping=NU, dt=dt_for(n_elem), cylinder=cyl
    )
    t0 = time.perf_counter()
    ref.run(10)  # numba compiles on the first steps
    compile_s = time.perf_counter() - t0
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        ref.run(substeps)
        times.append(time.perf_counter() - t0)
    return substeps / float(np.median(times)), compile_s


def cost_per_env_substep(n_elem: int, batch: int, contact: bool) -> dict:
    """XLA's own flop and byte counts for one substep, divided by the batch."""
    scene, state = jaxiil_scene(n_elem, batch, contact)
    compiled = fast_jit(lambda sc, st: advance(sc, st, 1)[0]).lower(scene, state).compile()
    cost = compiled.cost_analysis()
    cost = cost[0] if isinstance(cost, list) else cost
    hlo = compiled.as_text()
    return {
        "flops": cost.get("flops", float("nan")) / batch,
        "bytes": cost.get("bytes accessed", float("nan")) / batch,
        "fusions": hlo.count(" fusion("),
    }


def peak_flops() -> float | None:
    """fp32 peak of this host from its vector width, FMA and clock (None if unknown)."""
    try:
        with open("/proc/cpuinfo") as fh:
            info = fh.read()
    except OSError:
        return None
    import re

    ghz = re.search(r"@ ([0-9.]+)GHz", info)
    if not ghz:
        return None
    lanes = 16 if "avx512f" in info else 8 if "avx2" in info else 4
    fma = 2 if " fma" in info else 1
    # two vector FMA ports on the server cores this runs on
    return float(ghz.group(1)) * 1e9 * lanes * fma * 2 * (os.cpu_count() or 1)


def main() -> None:
    args = ARGS
    batches = args.batches or ([1, 1024] if args.quick else [1, 64, 256, 1024, 4096])
    n_elems = args.n_elem or ([20] if args.quick else [10, 20, 50, 100])
    substeps = 200 if args.quick else args.substeps
    repeats = 3 if args.quick else args.repeats
    use_pe = not args.no_pyelastica and pyelastica_ref.available()
    kernels = ["xla", "native"] if args.kernel == "both" else [args.kernel]
    if "native" in kernels and not native.available():
        print(f"fused kernel unavailable: {native.unavailable_reason()}", file=sys.stderr)
        if args.kernel == "native":
            sys.exit(2)
        kernels.remove("native")
    rows = []
    for n_elem in n_elems:
        for contact in (False, True):
            if use_pe:
                rate, comp = bench_pyelastica(n_elem, contact, max(substeps, 1000), repeats)
                rows.append(
                    dict(
                        backend="pyelastica",
                        kernel=None,
                        n_elem=n_elem,
                        batch=1,
                        contact=contact,
                        env_substeps_per_s=rate,
                        compile_s=comp,
                    )
                )
            for batch in batches:
                for kernel in kernels:
                    rate, comp = bench_jaxiil(
                        n_elem, batch, contact, substeps, repeats, args.devices, kernel
                    )
                    rows.append(
                        dict(
                            backend="jaxiil",
                            kernel=kernel,
                            n_elem=n_elem,
                            batch=batch,
                            contact=contact,
                            env_substeps_per_s=rate,
                            compile_s=comp,
                        )
                    )
                    if not args.json:
                        print(
                            f"  measured jaxiil/{kernel} n={n_elem} B={batch} contact={contact}: "
                            f"{rate:.3g}/s",
                            file=sys.stderr,
                        )
    baseline = {
        (r["n_elem"], r["contact"]): r["env_substeps_per_s"]
        for r in rows
        if r["backend"] == "pyelastica"
    }
    for r in rows:
        base = baseline.get((r["n_elem"], r["contact"]))
        r["vs_pyelastica"] = None if base is None else r["env_substeps_per_s"] / base
    result = {
        "machine": machine(),
        "jax": jax.__version__,
        "devices": jax.device_count(),
        "substeps_per_run": substeps,
        "repeats": repeats,
        "rows": rows,
    }
    if args.profile:
        prof = cost_per_env_substep(20, 1024, True)
        best = max(
            (
                r["env_substeps_per_s"]
                for r in rows
                if r["backend"] == "jaxiil"
                and r["kernel"] == "xla"
                and r["n_elem"] == 20
                and r["contact"]
                and r["batch"] == 1024
            ),
            default=None,
        )
        prof["peak_flops"] = peak_flops()
        if best:
            prof["achieved_flops"] = best * prof["flops"]
            prof["achieved_bytes_per_s"] = best * prof["bytes"]
        result["profile"] = prof
    if args.json:
        print(json.dumps(result, indent=1))
        return
    print(f"machine: {result['machine']}   jax {jax.__version__}   median of {repeats} runs")
    print(
        f"{'backend':<11}{'kernel':<8}{'n_elem':>7}{'batch':>7}{'contact':>9}{'env-substeps/s':>16}"
        f"{'x PyElastica':>14}{'compile s':>11}"
    )
    for r in rows:
        ratio = "" if r["vs_pyelastica"] is None else f"{r['vs_pyelastica']:.1f}"
        print(
            f"{r['backend']:<11}{r['kernel'] or '':<8}{r['n_elem']:>7}{r['batch']:>7}"
            f"{str(r['contact']):>9}"
            f"{r['env_substeps_per_s']:>16.3g}{ratio:>14}{r['compile_s']:>11.2f}"
        )
    if "profile" in result:
        p = result["profile"]
        print(
            f"\nper env-substep (n_elem 20, contact, XLA cost analysis): {p['flops']:.0f} flops, "
            f"{p['bytes']:.0f} bytes, {p['fusions']} fusions per substep"
        )
        if "achieved_flops" in p:
            peak = p["peak_flops"]
            share = (
                f" = {100 * p['achieved_flops'] / peak:.1f} % of the {peak / 1e9:.0f} GFLOP/s peak"
                if peak
                else ""
            )
            print(
                f"at B = 1024: {p['achieved_flops'] / 1e9:.2f} GFLOP/s{share}, "
                f"{p['achieved_bytes_per_s'] / 1e9:.1f} GB/s through the fusions"
            )


if __name__ == "__main__":
    main()
