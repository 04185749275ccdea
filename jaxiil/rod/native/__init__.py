"""`advance` as one fused CPU kernel (advance.cc), differentiable through the JAX reference.

    from jaxiil.rod import native
    if native.available():
        state, info = native.advance(scene, state, n_substeps)   # same result as rod.advance

Why it exists: on the CPU, `jaxiil.rod.advance` spends most of its time moving intermediates
between XLA's ~200 separate loops per substep and recomputing shared terms inside each of
them (docs/performance.md). The kernel runs all n_substeps substeps of a block of 16
environments (8 in float64) in local memory, every line of arithmetic one SIMD instruction
across the block, and the blocks on all cores.

What stays the same: the physics (advance.cc mirrors `jaxiil.rod.step.advance` term for term:
tests/rod/test_native.py holds it to the JAX code in float64 and to round-off in float32),
the pytrees, the final re-orthonormalisation and the per-rod blow-up test (both run in JAX
after the kernel). Reverse-mode gradients are those of `jaxiil.rod.advance` at the same
inputs (`jax.custom_vjp`: the backward pass re-runs the JAX scan), so `jax.grad` works as
before. Forward-mode (`jax.jvp`) is not defined; under `jax.vmap` the kernel is called once
per mapped entry (correct, not fast: give it a batch-minor stack instead).

CPU only, and only where a C++ compiler is found (built on first use, see `build.py`);
`available()` says whether it is, `unavailable_reason()` why not.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from jaxiil.rod import math as rm
from jaxiil.rod.native.build import SOURCE, NativeUnavailable, cpu_threads, register_kernels
from jaxiil.rod.step import Scene, StepInfo, _freeze_if_bad
from jaxiil.rod.step import advance as jax_advance
from jaxiil.rod.types import RodState

__all__ = ["NativeUnavailable", "advance", "available", "unavailable_reason"]

# XLA FFI target -> the handler symbol advance.cc exports
_TARGETS = {
    "jaxiil_rod_advance_f32": "JaxiilRodAdvanceF32",
    "jaxiil_rod_advance_f64": "JaxiilRodAdvanceF64",
}


@functools.cache
def _register() -> str | None:
    """Build, load and register the kernel; None on success, else the reason it failed."""
    return register_kernels("jaxiil_rod", (SOURCE,), _TARGETS)


def available() -> bool:
    """Whether `advance` can run here (builds the kernel on first call)."""
    return _register() is None


def unavailable_reason() -> str | None:
    """Why the kernel cannot run here, or None if it can."""
    return _register()


def _batch_minor(a, shape):
    """a broadcast to `shape` (whose last axis is the batch): an unbatched array gains it."""
    a = jnp.asarray(a)
    if a.ndim == len(shape) - 1:
        a = a[..., None]
    return jnp.broadcast_to(a, shape)


def _arguments(scene: Scene, state: RodState):
    """The kernel's 38 buffers in advance.cc's `Arg` order, each (..., B), and its flags."""
    p, dtype = scene.params, state.x.dtype
    n, B = p.n_elem, state.x.shape[-1]
    zeros = functools.partial(jnp.zeros, dtype=dtype)

    def field(a, *rows):
        return _batch_minor(jnp.asarray(a, dtype), (*rows, B))

    base, loads, cyl, planes = scene.base, scene.loads, scene.cylinders, scene.planes
    flags = 0
    if base is not None:
        flags |= 1
        base_args = [
            field(base.position, 3),
            field(base.directors, 3, 3),
            field(base.velocity, 3),
            field(base.omega, 3),
        ]
    else:
        base_args = [zeros((3, B)), zeros((3, 3, B)), zeros((3, B)), zeros((3, B))]
    load_args = []
    for bit, value, rows in (
        (2, loads.node_forces, (3, n + 1)),
        (4, loads.element_forces, (3, n)),
        (8, loads.element_torques, (3, n)),
        (16, loads.element_couples, (3, n)),
    ):
        if value is None:
            load_args.append(zeros((*rows, B)))
        else:
            flags |= bit
            load_args.append(field(value, *rows))
    if cyl is None and planes is None:
        contact_args = [zeros((B,))] * 3
    else:
        c = scene.contact
        contact_args = [field(c.stiffness), field(c.damping), field(c.friction_damping)]
    if cyl is None:
        cyl_args = [zeros((3, 0, B))] * 2 + [zeros((0, B))] * 3 + [zeros((3, 0, B))] * 2
    else:
        k = cyl.radius.shape[0]
        cyl_args = [
            field(cyl.center, 3, k),
            field(cyl.axis, 3, k),
            field(cyl.radius, k),
            field(cyl.half_length, k),
            field(cyl.friction, k),
            field(cyl.velocity, 3, k),
            field(cyl.omega, 3, k),
        ]
    if planes is None:
        plane_args = [zeros((3, 0, B)), zeros((3, 0, B)), zeros((0, B))]
    else:
        k = planes.friction.shape[0]
        plane_args = [
            field(planes.point, 3, k),
            field(planes.normal, 3, k),
            field(planes.friction, k),
        ]
    args = [
        state.x,
        state.v,
        state.Q,
        state.omega,
        field(p.rest_lengths, n),
        field(p.rest_voronoi_lengths, n - 1),
        field(p.radius, n),
        field(p.element_mass, n),
        field(p.node_mass, n + 1),
        field(p.inertia, 3, n),
        field(p.shear_stiffness, 3, n),
        field(p.bend_stiffness, 3, n - 1),
        field(p.rest_sigma, 3, n),
        field(p.rest_kappa, 3, n - 1),
        field(p.damping),
        field(p.gravity, 3),
        field(scene.dt),
        *base_args,
        *load_args,
        *contact_args,
        *cyl_args,
        *plane_args,
    ]
    return args, flags


def _call(scene: Scene, state: RodState, n_substeps: int, threads: int):
    """The kernel on a stack with one batch axis (..., B): (x, v, Q, omega, info)."""
    dtype = state.x.dtype
    if dtype not in (jnp.float32, jnp.float64):
        raise TypeError(f"the fused kernel runs float32 or float64 rods, not {dtype}")
    n, B = scene.params.n_elem, state.x.shape[-1]
    k = 0 if scene.cylinders is None else scene.cylinders.radius.shape[0]
    args, flags = _arguments(scene, state)
    out_shapes = [
        jax.ShapeDtypeStruct(s, dtype)
        for s in (
            (3, n + 1, B),
            (3, n + 1, B),
            (3, 3, n, B),
            (3, n, B),
            (3, n, B),
            (3, k, B),
            (3, k, B),
        )
    ]
    target = "jaxiil_rod_advance_f32" if dtype == jnp.float32 else "jaxiil_rod_advance_f64"
    call = jax.ffi.ffi_call(target, out_shapes, vmap_method="sequential")
    x, v, Q, omega, contact_forces, reaction_f, reaction_t = call(
        *args,
        n_substeps=np.int64(n_substeps),
        rigid_clamp=np.int64(scene.rigid_clamp),
        flags=np.int64(flags),
        threads=np.int64(threads),
    )
    reaction = None if scene.cylinders is None else (reaction_f, reaction_t)
    return x, v, Q, omega, StepInfo(contact_forces, reaction)


def _forward(scene: Scene, state: RodState, n_substeps: int, threads: int):
    single = state.t.ndim == 0
    if state.t.ndim > 1:
        raise ValueError(
            f"native.advance takes one rod or a stack with one batch axis, got batch shape "
            f"{state.t.shape}"
        )
    # one rod runs as a batch of one: the state gains the axis (`_arguments` broadcasts the
    # scene's arrays whether or not they carry it)
    run_state = jax.tree.map(lambda a: a[..., None], state) if single else state
    x, v, Q, omega, info = _call(scene, run_state, n_substeps, threads)
    if single:
        x, v, Q, omega = (a[..., 0] for a in (x, v, Q, omega))
        info = jax.tree.map(lambda a: a[..., 0], info)
    new = state.replace(
        x=x, v=v, Q=rm.reorthonormalize(Q), omega=omega, t=state.t + n_substeps * scene.dt
    )
    return _freeze_if_bad(scene, state, new), info


@functools.partial(jax.custom_vjp, nondiff_argnums=(2, 3))
def _advance(scene: Scene, state: RodState, n_substeps: int, threads: int):
    return _forward(scene, state, n_substeps, threads)


def _advance_fwd(scene, state, n_substeps, threads):
    return _forward(scene, state, n_substeps, threads), (scene, state)


def _advance_bwd(n_substeps, threads, saved, cotangent):
    scene, state = saved
    _, pullback = jax.vjp(lambda sc, st: jax_advance(sc, st, n_substeps), scene, state)
    return pullback(cotangent)


_advance.defvjp(_advance_fwd, _advance_bwd)


def advance(
    scene: Scene, state: RodState, n_substeps: int, threads: int | None = None
) -> tuple[RodState, StepInfo]:
    """`jaxiil.rod.advance(scene, state, n_substeps)`, computed by the fused kernel.

    Args:
      scene: as for `jaxiil.rod.advance`; its arrays may carry the batch axis or not.
      state: one rod, or a batch-minor stack with one batch axis (..., B).
      n_substeps: substeps to run (static), at least 1.
      threads: how many threads share the blocks of 16 environments (default: the cores
        this process may use).

    Returns:
      (state after n_substeps, re-orthonormalised and blow-up-checked as by
       `jaxiil.rod.advance`; the last substep's StepInfo).

    Raises:
      NativeUnavailable: the kernel cannot be built or loaded here.
    """
    reason = _register()
    if reason is not None:
        raise NativeUnavailable(reason)
    if n_substeps < 1:
        raise ValueError(f"n_substeps must be at least 1, got {n_substeps}")
    return _advance(scene, state, int(n_substeps), int(threads or cpu_threads()))
