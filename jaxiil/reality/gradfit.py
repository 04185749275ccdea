"""The diagnosis's train loss as a differentiable function, and a gradient fit of one magnitude.

The loss is the one the diagnosis's sweeps minimise (`diagnose.Diagnosis.train_losses`): the
squared geodesic angle between the simulated and the logged orientation of each IMU, summed
over the four sensors, averaged over the logged steps and then over the trials (rad^2). The
simulated orientations are the reality model's physics replayed under the effects
(`model.rollout`), then its sensing applied to the exact streams (`sensing.sense_sequence`), as
`Diagnosis.obs_of` does, so the sweep and the gradient mean the same thing and both keep the
working dtype (the env's observation is float32 by contract).

`fit_magnitude` is the gradient fit of one effect's scalar magnitude: a Newton step with the
sweep's curvature, then sign-adaptive steps (Rprop), each iterate projected into a trust
interval [lo, hi] around the start (the sweep's best), one `value_and_grad` per step (the loss
of each iterate comes with its gradient, so keeping the best iterate costs no extra replay).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from jaxiil.reality import model, rotations, sensing
from jaxiil.reality.effect_params import EffectParams, with_scalar


@struct.dataclass
class Batch:
    """The train trials the loss compares with.

    Attributes:
      actions: (N, K, 4); xy: (N, 2) object positions; yaw: (N,);
      real: (N, K, 4, 3, 3) logged orientations; mask: (N, K) 1.0 on logged steps.
    """

    actions: jax.Array
    xy: jax.Array
    yaw: jax.Array
    real: jax.Array
    mask: jax.Array


def make_batch(actions, xy, yaw, real, mask, dtype=None) -> Batch:
    """A Batch of numpy arrays in the working float dtype (float64 under jax_enable_x64)."""
    f = dtype or jnp.asarray(0.0).dtype
    return Batch(
        actions=jnp.asarray(actions, jnp.float32),
        xy=jnp.asarray(xy, f),
        yaw=jnp.asarray(yaw, f),
        real=jnp.asarray(real, f),
        mask=jnp.asarray(mask, f),
    )


def squared_angles(sim: jax.Array, real: jax.Array) -> jax.Array:
    """theta^2 of the rotation between sim and real (..., 3, 3), rad^2, (...).

    The squared norm of the log map: no square root, so smooth where the angle is zero
    (`rotations.log_so3` is gradient-safe at the identity).
    """
    w = rotations.log_so3(jnp.swapaxes(sim, -1, -2) @ real)
    return jnp.sum(w * w, axis=-1)


def simulated(env: model.RealityEnv, fx: EffectParams, actions, xy, yaw) -> jax.Array:
    """What a log of one trial would hold under fx: (K, 4, 3, 3), the first at rest."""
    params = env.make_params(fx)
    place = model.Placement(xy=xy, yaw=yaw)
    out = model.rollout(env, params, actions, place, jax.random.PRNGKey(0))
    return sensing.sense_sequence(
        fx, out["r0"], out["raw_true"], out["orientations"], env.sample_dt, env.history_length
    )


def batch_loss(env: model.RealityEnv, fx: EffectParams, batch: Batch):
    """The diagnosis's train loss and the simulated logs: (() rad^2, (N, K, 4, 3, 3)).

    Per trial the squared angle summed over the four sensors and averaged over the logged
    steps (as `diagnose._loss`), then the mean over trials.
    """

    def one(a, x, y, r, m):
        sim = simulated(env, fx, a, x, y)
        a2 = squared_angles(sim, r.astype(sim.dtype))  # (K, 4)
        return jnp.sum(a2 * m[:, None]) / jnp.sum(m), sim

    per, sims = jax.vmap(one)(batch.actions, batch.xy, batch.yaw, batch.real, batch.mask)
    return jnp.mean(per), sims


_COMPILED: dict = {}


def loss_and_grad(env: model.RealityEnv):
    """jit(value_and_grad(batch_loss)) in the effects (every float leaf), cached per env:
    fn(fx, batch) -> ((loss, simulated logs), gradient as an EffectParams).

    One compilation serves every effect and every point: the gradient of a scalar magnitude is
    the effects' gradient contracted with the tangent of `with_scalar` (`scalar_gradient`).
    """
    if env.base_env not in _COMPILED:
        _COMPILED[env.base_env] = jax.jit(
            jax.value_and_grad(lambda fx, b: batch_loss(env, fx, b), has_aux=True, allow_int=True)
        )
    return _COMPILED[env.base_env]


def scalar_gradient(
    env: model.RealityEnv, base: EffectParams, name: str, value: float, batch: Batch
) -> tuple[float, float]:
    """(loss, d loss / d value) of one effect's scalar magnitude (CLI units) on top of base.

    The chain rule through `with_scalar` by a forward-mode tangent, contracted with the
    reverse-mode gradient of every effect leaf (leaves the scalar does not move have a zero
    tangent and a finite gradient).
    """
    v = jnp.asarray(value, jnp.float32)
    fx, dfx = jax.jvp(lambda s: with_scalar(base, name, s), (v,), (jnp.ones_like(v),))
    (loss, _), g = loss_and_grad(env)(fx, batch)
    total = 0.0
    for a, b in zip(jax.tree.leaves(g), jax.tree.leaves(dfx), strict=True):
        if _is_float(a) and _is_float(b):
            total += float(jnp.sum(a * b))
    return float(loss), total


def _is_float(a) -> bool:
    return jnp.issubdtype(jnp.asarray(a).dtype, jnp.floating)


@dataclass
class GradFit:
    """What `fit_magnitude` found.

    Attributes:
      value: the best iterate's magnitude (CLI units); loss: its train loss, rad^2;
      start_loss: the loss at the start; values, losses, grads: every iterate's (the trace).
    """

    value: float
    loss: float
    start_loss: float
    values: list
    losses: list
    grads: list


def fit_magnitude(
    env: model.RealityEnv,
    base: EffectParams,
    name: str,
    start: float,
    bounds: tuple[float, float],
    batch: Batch,
    steps: int,
    curvature: float = 0.0,
    progress=None,
) -> GradFit:
    """Sign-adaptive gradient descent (Rprop) on one magnitude, bounded (module docstring).

    The first step is the Newton step -g / curvature with the sweep's curvature; after it each
    step moves against the gradient's sign by a step that grows by 1.2 while the sign holds and
    halves when it flips (the minimum was passed): a bisection that needs no learning rate
    tuned to the loss's scale, which differs by orders of magnitude between effects and trial
    sets. (Adam's momentum carries it past the minimum for several steps, too many when each
    step is a reverse pass through the whole simulation.) Every iterate is projected into the
    trust interval (a sigmoid parametrisation was tried first: near an end, where a sweep that
    finds an effect absent starts it, a step in v becomes an unbounded step in z).

    Args:
      start: the first iterate (the sweep's best), in bounds = (lo, hi), lo < hi.
      steps: gradient steps (each one value_and_grad of the batch loss).
      curvature: d2 loss / dv2 from the sweep (its parabola), rad^2 per unit^2; when positive
        the first step is the Newton step (at most a quarter of the interval), else an eighth
        of the interval.
    Returns:
      GradFit: the iterate with the lowest train loss (the start included).
    """
    lo, hi = float(bounds[0]), float(bounds[1])
    v = min(max(float(start), lo), hi)
    step, last_sign = 0.0, 0.0
    values, losses, grads = [], [], []
    for k in range(steps + 1):
        loss, g = scalar_gradient(env, base, name, v, batch)
        values.append(v)
        losses.append(loss)
        grads.append(g)
        if progress is not None:
            progress(f"gradient step {k} on {name}: {v:.5g}, train loss {loss:.4g} rad^2")
        if k == steps or not (np.isfinite(g) and np.isfinite(loss)) or g == 0.0:
            break
        sign = math.copysign(1.0, g)
        if last_sign == 0.0:
            newton = abs(g) / curvature if curvature > 0 else (hi - lo) / 8.0
            step = min(newton, (hi - lo) / 4.0)
        else:
            step *= 1.2 if sign == last_sign else 0.5
        v = min(max(v - sign * step, lo), hi)
        last_sign = sign
    finite = [i for i, lv in enumerate(losses) if np.isfinite(lv)]
    best = min(finite, key=lambda i: losses[i]) if finite else 0
    return GradFit(
        value=float(values[best]),
        loss=float(losses[best]),
        start_loss=float(losses[0]),
        values=values,
        losses=losses,
        grads=grads,
    )
