"""Compiler options jaxiil passes to `jax.jit` for its hot loops.

On an AVX-512 CPU, XLA:CPU still emits 256-bit vector loops unless told otherwise; asking for
512-bit ones made the blind-grasp env's batched step 13-14 % faster and the rod with contact
7 % faster (one pinned core, CPU time, side by side; docs/performance.md). Other backends and
CPUs get no options. The results differ from the default only by float round-off (another
order of vector lanes).
"""

from __future__ import annotations

import functools

import jax


@functools.cache
def _has_avx512() -> bool:
    try:
        with open("/proc/cpuinfo") as fh:
            return " avx512f" in fh.read()
    except OSError:
        return False


def fast_compiler_options() -> dict[str, object]:
    """`compiler_options` for `jax.jit` on this machine ({} where nothing is known to help)."""
    if jax.default_backend() != "cpu" or not _has_avx512():
        return {}
    return {"xla_cpu_prefer_vector_width": 512}


def fast_jit(fn, **kwargs):
    """`jax.jit(fn, **kwargs)` with `fast_compiler_options()` added."""
    return jax.jit(fn, compiler_options=fast_compiler_options() or None, **kwargs)
