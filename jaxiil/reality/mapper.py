"""The recurrent observation mapper: real IMU observations into the simulator's observation space.

The paper's first adaptation stage ("Sim-to-real transfer"): a recurrent network trained on
synchronized real and simulated trajectories under the same actions, so that what the policy
sees on the robot looks like what it saw in training. Here:

    h_k = GRU(o_k^real, h_{k-1})        (stacked layers, `jaxiil.agents.networks.GRUCell`)
    m_k = o_k^real + W h_k + b          (residual, the default; `W h_k + b` otherwise)
    o_k^mapped = polar(m_k)             (each 3x3 block projected to the nearest rotation)

The parameters are exactly the arrays `mapper/...` that docs/policy_format.md reserves
(`mapper/gru{l}/{w_x,b_x,w_h,b_hn}`, `mapper/out/{w,b}`), so `jaxiil export` copies them and the
numpy policy (`jaxiil.deploy.policy`) runs the same map on the robot. The output layer starts at
zero: a fresh residual mapper is the identity, and training can only start from the unmapped
error.

The loss is the mean squared error between the raw output `m_k` and the simulated observation
(no SVD inside the gradient); the projection is applied wherever the output is used as an
observation (fine-tuning, evaluation, the deployed policy) and in the reported errors, which are
geodesic angles between the projected output and the simulated rotation.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import optax

from jaxiil.agents.networks import GRUCell
from jaxiil.atomic import save_npz
from jaxiil.errors import InputError

Carry = tuple[jax.Array, ...]
MAPPER_FORMAT = "jaxiil-mapper"
MAPPER_VERSION = 1


@dataclass(frozen=True)
class MapperSpec:
    """The static description of a mapper.

    Attributes:
      obs_dim: observation size (36 for the arm: four row-major 3x3 rotations).
      gru_sizes: hidden size of each GRU layer.
      residual: the output is added to the raw observation (else it replaces it).
      project_rotations: the mapped observation's 3x3 blocks are projected to rotations
        (requires obs_dim a multiple of 9).
    """

    obs_dim: int
    gru_sizes: tuple[int, ...] = (64,)
    residual: bool = True
    project_rotations: bool = True

    def __post_init__(self) -> None:
        if self.obs_dim < 1:
            raise InputError(f"mapper: obs_dim must be >= 1, got {self.obs_dim}")
        if not self.gru_sizes or any(h < 1 for h in self.gru_sizes):
            raise InputError(f"mapper: gru_sizes must be positive sizes, got {self.gru_sizes}")
        if self.project_rotations and self.obs_dim % 9:
            raise InputError(
                f"mapper: project_rotations needs 3x3 blocks, obs_dim {self.obs_dim} is not a "
                "multiple of 9"
            )

    def header(self) -> dict[str, Any]:
        """The `mapper` entry of a policy header (docs/policy_format.md)."""
        return {
            "gru_sizes": list(self.gru_sizes),
            "residual": self.residual,
            "project_rotations": self.project_rotations,
        }


class ObservationMapper(nn.Module):
    """One step: `(carry, obs (..., D)) -> (carry', raw mapped obs (..., D))` (unprojected)."""

    gru_sizes: tuple[int, ...]
    obs_dim: int
    residual: bool = True

    @nn.compact
    def __call__(self, carry: Carry, obs: jax.Array) -> tuple[Carry, jax.Array]:
        x, new = obs, []
        for layer, size in enumerate(self.gru_sizes):
            h, x = GRUCell(size, name=f"gru{layer}")(carry[layer], x)
            new.append(h)
        # zero output layer: an untrained residual mapper is exactly the identity
        out = nn.Dense(
            self.obs_dim,
            name="out",
            kernel_init=nn.initializers.zeros_init(),
            bias_init=nn.initializers.zeros_init(),
        )(x)
        return tuple(new), (obs + out if self.residual else out)


def _module(spec: MapperSpec) -> ObservationMapper:
    return ObservationMapper(tuple(spec.gru_sizes), spec.obs_dim, spec.residual)


def zero_carry(spec: MapperSpec, batch_shape: tuple[int, ...] = ()) -> Carry:
    """The mapper's state at the start of a trial: one zero (..., H_l) array per layer."""
    return tuple(jnp.zeros(batch_shape + (h,), jnp.float32) for h in spec.gru_sizes)


def init_params(spec: MapperSpec, key: jax.Array) -> Any:
    """Fresh flax parameters `{"params": {"gru0": ..., "out": ...}}`."""
    return _module(spec).init(key, zero_carry(spec), jnp.zeros((spec.obs_dim,)))


def step(spec: MapperSpec, params: Any, carry: Carry, obs: jax.Array) -> tuple[Carry, jax.Array]:
    """One control step: carry (..., H), obs (..., D) -> carry', mapped (..., D), projected
    to rotations if the spec says so."""
    carry, raw = _module(spec).apply(params, carry, obs)
    return carry, (project_rotations(raw) if spec.project_rotations else raw)


def map_sequence(spec: MapperSpec, params: Any, obs: jax.Array, project: bool = True) -> jax.Array:
    """Map whole trials from the zero state.

    Args:
      obs: (T, ..., D) time-major raw observations, each trial starting at index 0.
      project: project the output to rotations (when the spec does); False gives the raw
        output the loss is computed on.

    Returns:
      (T, ..., D) mapped observations.
    """
    module = _module(spec)

    def body(c, o):
        c, raw = module.apply(params, c, o)
        return c, raw

    _, raw = jax.lax.scan(body, zero_carry(spec, obs.shape[1:-1]), obs)
    return project_rotations(raw) if (project and spec.project_rotations) else raw


def project_rotations(obs: jax.Array) -> jax.Array:
    """Each row-major 3x3 block of (..., 9k) replaced by its nearest rotation (polar factor).

    The nearest rotation in the Frobenius norm is U diag(1, 1, det(U V^T)) V^T for M = U S V^T;
    the sign on the last column keeps det = +1 when M is close to a reflection.
    """
    m = obs.reshape(obs.shape[:-1] + (-1, 3, 3))
    u, _, vt = jnp.linalg.svd(m)
    d = jnp.sign(jnp.linalg.det(u @ vt))
    # sign() is 0 only for a singular U V^T, which an SVD never returns; guard anyway
    d = jnp.where(d == 0, 1.0, d)
    u = u.at[..., :, 2].multiply(d[..., None])
    return (u @ vt).reshape(obs.shape)


def geodesic_deg(a: jax.Array, b: jax.Array) -> jax.Array:
    """Angle of R_a^T R_b per 3x3 block, in degrees: (..., 9k), (..., 9k) -> (..., k).

    For matrices that are not exact rotations the trace is clipped to the valid range.
    """
    ra = a.reshape(a.shape[:-1] + (-1, 3, 3))
    rb = b.reshape(b.shape[:-1] + (-1, 3, 3))
    trace = jnp.sum(ra * rb, axis=(-2, -1))  # trace(R_a^T R_b)
    cos = jnp.clip(0.5 * (trace - 1.0), -1.0, 1.0)
    return jnp.degrees(jnp.arccos(cos))


# ---- training ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class FitConfig:
    """How the mapper is trained.

    Attributes:
      steps: Adam updates.
      batch_size: trials per update (all if fewer).
      learning_rate: Adam step size (cosine-decayed to 10 % over `steps`).
      holdout_fraction: fraction of trials kept out of training, for the reported error.
      validation_fraction: fraction of the remaining trials set aside for early stopping (the
        parameters of the checkpoint with the lowest validation MSE are kept; 0: the last).
      weight_decay: decoupled weight decay (AdamW); paired data are few trials.
      max_grad_norm: global-norm gradient clip.
    """

    steps: int = 1500
    batch_size: int = 32
    learning_rate: float = 3e-3
    holdout_fraction: float = 0.25
    validation_fraction: float = 0.0
    weight_decay: float = 0.0
    max_grad_norm: float = 1.0

    def __post_init__(self) -> None:
        if self.steps < 1 or self.batch_size < 1:
            raise InputError("mapper fit: steps and batch_size must be >= 1")
        if not 0.0 < self.holdout_fraction < 1.0:
            raise InputError(
                f"mapper fit: holdout_fraction must be in (0, 1), got {self.holdout_fraction}"
            )
        if not 0.0 <= self.validation_fraction < 1.0 or self.weight_decay < 0:
            raise InputError("mapper fit: validation_fraction in [0, 1), weight_decay >= 0")
        if not self.learning_rate > 0:
            raise InputError(f"mapper fit: learning_rate must be > 0, got {self.learning_rate}")


def _mse(spec: MapperSpec, params: Any, real: jax.Array, sim: jax.Array) -> jax.Array:
    return jnp.mean((map_sequence(spec, params, real, project=False) - sim) ** 2)


def errors(spec: MapperSpec, params: Any | None, real: jax.Array, sim: jax.Array) -> dict:
    """Mean errors of mapped (or, with params None, raw) observations against simulation.

    Args:
      real, sim: (T, N, D) time-major trials.

    Returns:
      {"mse": raw-output MSE, "geodesic_deg": mean angle (rotations only),
       "geodesic_deg_per_sensor": list (rotations only)}.
    """
    raw = real if params is None else map_sequence(spec, params, real, project=False)
    out = {"mse": float(jnp.mean((raw - sim) ** 2))}
    if spec.project_rotations:
        used = project_rotations(raw)
        per = geodesic_deg(used, sim).mean(axis=tuple(range(sim.ndim - 1)))
        out["geodesic_deg"] = float(per.mean())
        out["geodesic_deg_per_sensor"] = [float(v) for v in per]
    return out


def split_trials(n: int, holdout_fraction: float, key: jax.Array) -> tuple[np.ndarray, np.ndarray]:
    """A random split of n trials into (train, held-out) index arrays, both non-empty."""
    if n < 2:
        raise InputError(f"mapper fit: need at least 2 trials to hold some out, got {n}")
    perm = np.asarray(jax.random.permutation(key, n))
    n_out = min(max(1, int(round(holdout_fraction * n))), n - 1)
    return np.sort(perm[n_out:]), np.sort(perm[:n_out])


def fit(
    spec: MapperSpec,
    real: np.ndarray,
    sim: np.ndarray,
    key: jax.Array,
    cfg: FitConfig = FitConfig(),  # noqa: B008 (frozen, immutable)
    progress: bool = False,
) -> tuple[Any, dict[str, Any]]:
    """Train a mapper on paired trials and report its held-out error.

    Args:
      real: (N, T, D) observations from the real arm (or the reality model).
      sim: (N, T, D) nominal-simulation observations under the same actions from the same
        initial states, step for step.
      key: PRNG key (initialisation, split, batches).

    Returns:
      (params, report): report holds the split sizes, the loss curve (every 5 %), the step
      whose parameters were kept, and
      `train` / `heldout` / `heldout_unmapped` errors (see `errors`).

    Raises:
      InputError: mismatched shapes, non-finite data or too few trials.
    """
    real = np.asarray(real, np.float32)
    sim = np.asarray(sim, np.float32)
    if real.shape != sim.shape or real.ndim != 3 or real.shape[-1] != spec.obs_dim:
        raise InputError(
            f"mapper fit: real {real.shape} and sim {sim.shape} must both be "
            f"(trials, steps, {spec.obs_dim})"
        )
    if not (np.all(np.isfinite(real)) and np.all(np.isfinite(sim))):
        raise InputError("mapper fit: the paired observations hold non-finite values")
    k_init, k_split, k_batch = jax.random.split(key, 3)
    train_idx, held_idx = split_trials(real.shape[0], cfg.holdout_fraction, k_split)
    val_idx = train_idx[:0]
    if cfg.validation_fraction > 0:
        k_split, k_val = jax.random.split(k_split)
        fit_pos, val_pos = split_trials(len(train_idx), cfg.validation_fraction, k_val)
        train_idx, val_idx = train_idx[fit_pos], train_idx[val_pos]
    tm = lambda x: jnp.asarray(np.swapaxes(x, 0, 1))  # noqa: E731 (N, T, D) -> (T, N, D)
    r_train, s_train = tm(real[train_idx]), tm(sim[train_idx])
    r_held, s_held = tm(real[held_idx]), tm(sim[held_idx])
    r_val, s_val = tm(real[val_idx]), tm(sim[val_idx])
    params = init_params(spec, k_init)
    schedule = optax.cosine_decay_schedule(cfg.learning_rate, cfg.steps, alpha=0.1)
    tx = optax.chain(
        optax.clip_by_global_norm(cfg.max_grad_norm),
        optax.adamw(schedule, weight_decay=cfg.weight_decay),
    )
    opt = tx.init(params)
    batch = min(cfg.batch_size, len(train_idx))
    n_train = len(train_idx)

    def update(data, carry, k):
        r, s = data
        p, o = carry
        pick = jax.random.choice(k, n_train, (batch,), replace=False)
        loss, grads = jax.value_and_grad(lambda q: _mse(spec, q, r[:, pick], s[:, pick]))(p)
        upd, o = tx.update(grads, o, p)
        return (optax.apply_updates(p, upd), o), loss

    # twenty chunks (a progress line, a point of the loss curve and an early-stopping check
    # each); at most two chunk lengths, so at most two compilations
    per_chunk = max(1, math.ceil(cfg.steps / 20))
    run_chunk = jax.jit(lambda data, c, ks: jax.lax.scan(partial(update, data), c, ks))
    val_mse = jax.jit(partial(_mse, spec))
    keys = jax.random.split(k_batch, cfg.steps)
    curve, done, carry = [], 0, (params, opt)
    best = (float(val_mse(params, r_val, s_val)), 0, params) if len(val_idx) else None
    while done < cfg.steps:
        ks = keys[done : done + per_chunk]
        carry, losses = run_chunk((r_train, s_train), carry, ks)
        done += len(ks)
        point = {"step": done, "train_mse": float(jnp.mean(losses))}
        if best is not None:
            point["validation_mse"] = float(val_mse(carry[0], r_val, s_val))
            if point["validation_mse"] < best[0]:
                best = (point["validation_mse"], done, carry[0])
        curve.append(point)
        if progress:
            extra = f", validation {point['validation_mse']:.3g}" if best is not None else ""
            print(f"mapper: step {done}/{cfg.steps}, train mse {point['train_mse']:.3g}{extra}")
    params = carry[0] if best is None else best[2]
    report = {
        "trials": {
            "train": int(len(train_idx)),
            "validation": int(len(val_idx)),
            "heldout": int(len(held_idx)),
        },
        "kept_step": done if best is None else best[1],
        "steps_per_trial": int(real.shape[1]),
        "fit": {
            "steps": cfg.steps,
            "batch_size": batch,
            "learning_rate": cfg.learning_rate,
            "holdout_fraction": cfg.holdout_fraction,
            "validation_fraction": cfg.validation_fraction,
            "weight_decay": cfg.weight_decay,
        },
        "curve": curve,
        "train": errors(spec, params, r_train, s_train),
        "heldout": errors(spec, params, r_held, s_held),
        "heldout_unmapped": errors(spec, None, r_held, s_held),
    }
    return params, report


# ---- files ------------------------------------------------------------------------------------


def mapper_arrays(params: Any) -> dict[str, np.ndarray]:
    """The documented float32 arrays `mapper/gru{l}/...`, `mapper/out/{w,b}` of a mapper."""
    p = params["params"] if "params" in params else params
    f32 = lambda x: np.asarray(x, np.float32)  # noqa: E731
    arrays = {}
    layers = sorted((k for k in p if k.startswith("gru")), key=lambda k: int(k[3:]))
    for name in layers:
        for leaf in ("w_x", "b_x", "w_h", "b_hn"):
            arrays[f"mapper/{name}/{leaf}"] = f32(p[name][leaf])
    arrays["mapper/out/w"] = f32(p["out"]["kernel"])
    arrays["mapper/out/b"] = f32(p["out"]["bias"])
    return arrays


def params_from_arrays(arrays: dict[str, np.ndarray], spec: MapperSpec) -> Any:
    """The flax parameters of `mapper_arrays`' output."""
    p: dict[str, Any] = {}
    for layer in range(len(spec.gru_sizes)):
        p[f"gru{layer}"] = {
            leaf: jnp.asarray(arrays[f"mapper/gru{layer}/{leaf}"])
            for leaf in ("w_x", "b_x", "w_h", "b_hn")
        }
    p["out"] = {
        "kernel": jnp.asarray(arrays["mapper/out/w"]),
        "bias": jnp.asarray(arrays["mapper/out/b"]),
    }
    return {"params": p}


def _expected_shapes(spec: MapperSpec) -> dict[str, tuple[int, ...]]:
    shapes, d = {}, spec.obs_dim
    for layer, h in enumerate(spec.gru_sizes):
        shapes[f"mapper/gru{layer}/w_x"] = (d, 3 * h)
        shapes[f"mapper/gru{layer}/b_x"] = (3 * h,)
        shapes[f"mapper/gru{layer}/w_h"] = (h, 3 * h)
        shapes[f"mapper/gru{layer}/b_hn"] = (h,)
        d = h
    shapes["mapper/out/w"] = (d, spec.obs_dim)
    shapes["mapper/out/b"] = (spec.obs_dim,)
    return shapes


def save_mapper(
    path: str | Path, spec: MapperSpec, params: Any, report: dict | None = None
) -> Path:
    """Write `mapper.npz`: a JSON `header` (spec, report) and the documented arrays, atomically."""
    header = {
        "format": MAPPER_FORMAT,
        "version": MAPPER_VERSION,
        "obs_dim": spec.obs_dim,
        **spec.header(),
        "report": report or {},
    }
    save_npz(
        str(path), header=np.array(json.dumps(header, allow_nan=False)), **mapper_arrays(params)
    )
    return Path(path)


def load_mapper(path: str | Path) -> tuple[MapperSpec, Any, dict[str, Any]]:
    """Read a `mapper.npz`.

    Returns:
      (spec, flax params, the header: spec fields and the training report).

    Raises:
      InputError: no such file, another format or version, a missing or misshapen array.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"mapper {path}: no such file")
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
        header = json.loads(str(arrays.pop("header")[()]))
    except (OSError, ValueError, KeyError, EOFError) as err:
        raise InputError(f"mapper {path}: not a readable mapper file ({err})") from None
    if header.get("format") != MAPPER_FORMAT or header.get("version") != MAPPER_VERSION:
        raise InputError(
            f"mapper {path}: format {header.get('format')!r} version {header.get('version')!r}, "
            f"expected {MAPPER_FORMAT!r} version {MAPPER_VERSION}"
        )
    try:
        spec = MapperSpec(
            obs_dim=int(header["obs_dim"]),
            gru_sizes=tuple(int(h) for h in header["gru_sizes"]),
            residual=bool(header["residual"]),
            project_rotations=bool(header["project_rotations"]),
        )
    except (KeyError, TypeError, ValueError) as err:
        raise InputError(f"mapper {path}: header field missing or malformed ({err})") from None
    for key, shape in _expected_shapes(spec).items():
        if key not in arrays:
            raise InputError(f"mapper {path}: array '{key}' is missing")
        if arrays[key].shape != shape:
            raise InputError(
                f"mapper {path}: array '{key}' has shape {arrays[key].shape}, expected {shape}"
            )
        if not np.all(np.isfinite(arrays[key])):
            raise InputError(f"mapper {path}: array '{key}' holds non-finite values")
    return spec, params_from_arrays(arrays, spec), header
