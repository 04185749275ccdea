"""The blind-grasp env's chunk of coupled substeps as one fused CPU kernel (chunk.cc).

    env.step_batch(keys, states, actions, params, kernel="native")   # or "auto"

Why it exists: with the rod on its fused kernel (`jaxiil.rod.native`), an env whose other
half of each substep (servos, tendons, ground, object, PID, running sums) stays in XLA would
pay XLA's per-substep costs for that half and round-trip the rod's state through memory every
substep. chunk.cc runs `BlindGraspEnv._chunk` (`rod.advance_coupled` with the env's hooks) for
all substeps of a chunk on a block of 16 envs (8 in float64) in local memory, one SIMD lane per
env, the rod's substep being rod_kernel.h's, the blocks on all cores.

What stays the same: the physics, term for term in the JAX code's order (tests/arm/
test_native_env.py holds `step_batch(kernel="native")` to the XLA path to 1e-9 in float64),
the pytrees, and the JAX tail of each chunk (the directors' re-orthonormalisation and the
rod's blow-up test). Reverse-mode gradients are those of the XLA chunk at the same inputs
(`jax.custom_vjp`: the backward pass re-runs `BlindGraspEnv._chunk`); forward mode
(`jax.jvp`) is not defined.

Precision: the kernel computes in the rod's float type (`state.rod.x.dtype`), every input cast
to it. Under `jax.enable_x64` the default EnvParams keep some float32 leaves (the PID gains,
the base, the tendon routing), where the XLA path then computes those terms in float32; the
kernel computes them in float64, so there the two agree only to float32 round-off (cast
params and states to float64 for a float64 reference; the test does).

CPU only, and only where a C++ compiler is found (built on first use with
`jaxiil.rod.native.build.build_library`); `available()` says whether it is,
`unavailable_reason()` why not.
"""

from __future__ import annotations

import functools
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from jaxiil.arm import base as base_mod
from jaxiil.arm import objects
from jaxiil.rod import Scene
from jaxiil.rod import math as rm
from jaxiil.rod.native.build import NativeUnavailable, cpu_threads, register_kernels
from jaxiil.rod.step import _freeze_if_bad

__all__ = ["NativeUnavailable", "available", "chunk", "unavailable_reason"]

SOURCE = Path(__file__).with_name("chunk.cc")
_TARGETS = {
    "jaxiil_arm_chunk_f32": "JaxiilArmChunkF32",
    "jaxiil_arm_chunk_f64": "JaxiilArmChunkF64",
}


@functools.cache
def _register() -> str | None:
    """Build, load and register the kernel; None on success, else the reason it failed."""
    return register_kernels("jaxiil_arm", (SOURCE,), _TARGETS)


def available() -> bool:
    """Whether `chunk` can run here (builds the kernel on first call)."""
    return _register() is None


def unavailable_reason() -> str | None:
    """Why the kernel cannot run here, or None if it can."""
    return _register()


def _ground_constants(body: objects.ObjectBody, dt):
    """objects.ground_wrench's stiffness, damping and friction slope per rim point, (*B) each
    (the same expressions, so the same values in every precision)."""
    n_bottom = jnp.sum(jnp.abs(body.rim[2] - jnp.min(body.rim[2], axis=0)) < 1e-6, axis=0)
    k = body.mass * objects.GROUND_OMEGA**2 / n_bottom
    c = 2.0 * objects.GROUND_ZETA * body.mass * objects.GROUND_OMEGA / n_bottom
    gamma = objects.GROUND_FRICTION_DAMPING * body.mass / (dt * n_bottom)
    return k, c, gamma


def _arguments(env, params, rod_params, held, rod_start, c0):
    """chunk.cc's 66 buffers in its `EArg` order, each (..., B) of the rod's float type."""
    from jaxiil.arm.env import _ground

    dtype = rod_start.x.dtype
    n, B = rod_params.n_elem, rod_start.x.shape[-1]

    def field(a, *rows):
        a = jnp.asarray(a, dtype)
        if a.ndim == len(rows):  # one env's value (no batch axis) for all
            a = a[..., None]
        return jnp.broadcast_to(a, (*rows, B))

    dt = env.dt
    base, obj, acc, body = c0.base, c0.obj, c0.acc, held.body
    k, m = body.parts.radius.shape[0], body.rim.shape[1]
    ground = _ground()
    g_k, g_c, g_gamma = _ground_constants(body, dt)
    contact = params.contact
    state = [
        field(rod_start.x, 3, n + 1),
        field(rod_start.v, 3, n + 1),
        field(rod_start.Q, 3, 3, n),
        field(rod_start.omega, 3, n),
        field(base.position, 3),
        field(base.velocity, 3),
        field(base.integral, 3),
        field(base.target, 3),
        field(c0.spool, 2),
        field(c0.tension, 2),
        field(c0.channel.sigma, 2, n),
        field(c0.channel.slide, 2, n),
        field(c0.channel.hold, 2),
        field(obj.position, 3),
        field(obj.rotation, 3, 3),
        field(obj.velocity, 3),
        field(obj.omega, 3),
        field(acc.v_sum, 3),
        field(acc.v_sq),
        field(acc.f_sum, n),
        field(acc.f_max, n),
    ]
    p = rod_params
    rod_args = [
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
    ]
    env_args = [
        field(params.tendon_offsets, 2, 3, n),
        field(params.tendon_anchors, 2, 3),
        field(params.tendon_rest_length, 2),
        field(params.tendon_friction, 2),
        field(held.spool_target, 2),
        field(params.tendon_friction_length),
        field(params.spool_speed * dt),  # tendons.servo_step's step, as it computes it
        field(held.tendon_stiffness),
        field(params.tendon_stall_tension),
        field(params.kp),
        field(params.ki),
        field(params.kd),
        field(params.base_directors, 3, 3),
        field(contact.stiffness),
        field(contact.damping),
        field(contact.friction_damping),
        field(ground.point[:, 0], 3),
        field(ground.normal[:, 0], 3),
        field(ground.friction[0]),
        field(body.parts.offset, 3, k),
        field(body.parts.axis, 3, k),
        field(body.parts.radius, k),
        field(body.parts.half_length, k),
        field(body.mass),
        field(body.inertia, 3, 3),
        field(body.inertia_inv, 3, 3),
        field(body.friction),
        field(params.gravity, 3),
        field(body.rim, 3, m),
        field(g_k),
        field(g_c),
        field(g_gamma),
        field(body.ground_friction),
    ]
    return state + rod_args + env_args


def _forward(env, threads, params, rod_params, held, rod_start, c0):
    """The kernel's chunk, with the XLA path's tail (re-orthonormalisation, blow-up test)."""
    dtype = rod_start.x.dtype
    if dtype not in (jnp.float32, jnp.float64):
        raise TypeError(f"the fused kernel runs float32 or float64 rods, not {dtype}")
    if rod_start.x.ndim != 3:
        raise ValueError(
            f"native.chunk takes a batch-minor stack with one batch axis, x (3, n+1, B); got "
            f"x of shape {rod_start.x.shape}"
        )
    # the XLA chunk's outputs: their shapes and dtypes are the kernel's results'
    ref_rod, ref_c = jax.eval_shape(env._chunk, params, rod_params, held, rod_start, c0)
    args = _arguments(env, params, rod_params, held, rod_start, c0)
    out_shapes = [jax.ShapeDtypeStruct(a.shape, dtype) for a in args[:21]]
    target = "jaxiil_arm_chunk_f32" if dtype == jnp.float32 else "jaxiil_arm_chunk_f64"
    call = jax.ffi.ffi_call(target, out_shapes, vmap_method="sequential")
    out = call(
        *args,
        n_substeps=np.int64(env.chunk_substeps),
        dt=np.float64(env.dt),
        threads=np.int64(threads),
    )
    x, v, Q, omega, b_pos, b_vel, b_int, b_target = out[:8]
    spool, tension, sigma, slide, hold = out[8:13]
    o_pos, o_rot, o_vel, o_omega, v_sum, v_sq, f_sum, f_max = out[13:]

    def like(ref, a):
        return a.astype(ref.dtype).reshape(ref.shape)

    base = c0.base.replace(position=b_pos, velocity=b_vel, integral=b_int, target=b_target)
    gains = base_mod.PIDGains(params.kp, params.ki, params.kd)
    c = c0.replace(
        base=base,
        base_next=base_mod.pid_step(base, gains, env.dt),  # as the last react computes it
        spool=spool,
        tension=tension,
        channel=c0.channel.replace(sigma=sigma, slide=slide, hold=hold),
        obj=c0.obj.replace(position=o_pos, rotation=o_rot, velocity=o_vel, omega=o_omega),
        acc=c0.acc.replace(v_sum=v_sum, v_sq=v_sq, f_sum=f_sum, f_max=f_max),
    )
    c = jax.tree.map(like, ref_c, c)
    new = rod_start.replace(
        x=x,
        v=v,
        Q=rm.reorthonormalize(Q),
        omega=omega,
        t=rod_start.t + env.chunk_substeps * env.dt,
    )
    scene = Scene(params=rod_params, dt=jnp.asarray(env.dt))
    new = _freeze_if_bad(scene, rod_start, new)
    return jax.tree.map(like, ref_rod, new), c


@functools.partial(jax.custom_vjp, nondiff_argnums=(0, 1))
def _chunk(env, threads, params, rod_params, held, rod_start, c0):
    return _forward(env, threads, params, rod_params, held, rod_start, c0)


def _chunk_fwd(env, threads, params, rod_params, held, rod_start, c0):
    out = _forward(env, threads, params, rod_params, held, rod_start, c0)
    return out, (params, rod_params, held, rod_start, c0)


def _chunk_bwd(env, threads, saved, cotangent):
    _, pullback = jax.vjp(env._chunk, *saved)
    return pullback(cotangent)


_chunk.defvjp(_chunk_fwd, _chunk_bwd)


def chunk(env, params, rod_params, held, rod_start, c0, threads: int | None = None):
    """`env._chunk(params, rod_params, held, rod_start, c0)`, computed by the fused kernel.

    Args:
      env: the BlindGraspEnv (its dt and chunk length; static).
      params, rod_params, held, rod_start, c0: as for `BlindGraspEnv._chunk` on a batch:
        batch-minor (env axis last), shared params with a trailing axis of one.
      threads: how many threads share the blocks of envs (default: the cores this process
        may use).

    Returns:
      (the rod at the chunk's end, re-orthonormalised and blow-up-checked as by
       `rod.advance_coupled`; the carried `_Coupled` at its end), the XLA path's dtypes.

    Raises:
      NativeUnavailable: the kernel cannot be built or loaded here.
    """
    reason = _register()
    if reason is not None:
        raise NativeUnavailable(reason)
    return _chunk(env, int(threads or cpu_threads()), params, rod_params, held, rod_start, c0)
