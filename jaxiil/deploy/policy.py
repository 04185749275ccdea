"""The numpy forward pass of an exported policy (docs/policy_format.md), for the robot.

Stacked GRU cells (the cell of `flax.linen.GRUCell`, gate order r, z, n), an MLP head and the
deterministic action `tanh(mean)` (in a gated actor, format version 2, the mean of two heads
mixed by the actor's phase reading), optionally after a recurrent observation mapper (whose
output's 3x3 blocks are projected to rotations when its header entry has
`project_rotations: true`, as `jaxiil gap adapt` writes it). All in
float32, one observation at a time, the hidden states kept between calls.
"""

from __future__ import annotations

import os

import numpy as np

from ..errors import InputError
from .policy_format import read_policy_npz


def _sigmoid(x: np.ndarray) -> np.ndarray:
    # the tanh form never overflows exp() for large |x|, unlike 1 / (1 + exp(-x))
    return np.float32(0.5) * (np.tanh(np.float32(0.5) * x) + np.float32(1.0))


def _gelu(x: np.ndarray) -> np.ndarray:
    # the tanh approximation, as jax.nn.gelu (and so flax.linen.gelu) computes by default
    c = np.float32(np.sqrt(2.0 / np.pi))
    return np.float32(0.5) * x * (np.float32(1.0) + np.tanh(c * (x + np.float32(0.044715) * x**3)))


_ACTIVATIONS = {
    "relu": lambda x: np.maximum(x, np.float32(0.0)),
    "tanh": np.tanh,
    "elu": lambda x: np.where(x > 0, x, np.expm1(np.minimum(x, np.float32(0.0)))),
    "silu": lambda x: x * _sigmoid(x),
    "gelu": _gelu,
}


def gru_step(
    x: np.ndarray,
    h: np.ndarray,
    w_x: np.ndarray,
    b_x: np.ndarray,
    w_h: np.ndarray,
    b_hn: np.ndarray,
) -> np.ndarray:
    """One GRU cell step (docs/policy_format.md; `flax.linen.GRUCell`).

    Args:
      x: (D,) input.
      h: (H,) hidden state.
      w_x: (D, 3H), b_x: (3H,), w_h: (H, 3H), b_hn: (H,); gates stacked r, z, n.

    Returns:
      (H,) the new hidden state.
    """
    gx_r, gx_z, gx_n = np.split(x @ w_x + b_x, 3)
    gh_r, gh_z, gh_n = np.split(h @ w_h, 3)
    r = _sigmoid(gx_r + gh_r)
    z = _sigmoid(gx_z + gh_z)
    n = np.tanh(gx_n + r * (gh_n + b_hn))
    return (np.float32(1.0) - z) * n + z * h


def project_rotations(obs: np.ndarray) -> np.ndarray:
    """Each row-major 3x3 block of (9k,) replaced by its nearest rotation (the polar factor
    U diag(1, 1, det(U V^T)) V^T of M = U S V^T), as `jaxiil.reality.mapper` does."""
    m = obs.reshape(-1, 3, 3)
    u, _, vt = np.linalg.svd(m)
    d = np.sign(np.linalg.det(u @ vt))
    d = np.where(d == 0, np.float32(1.0), d).astype(np.float32)
    u = u.copy()
    u[:, :, 2] *= d[:, None]
    return (u @ vt).reshape(obs.shape).astype(np.float32)


class _GRUStack:
    """Stacked GRU layers `{prefix}/gru{l}/...` with their hidden states."""

    def __init__(self, arrays: dict[str, np.ndarray], prefix: str, sizes: list[int]):
        self.layers = [
            tuple(arrays[f"{prefix}/gru{layer}/{k}"] for k in ("w_x", "b_x", "w_h", "b_hn"))
            for layer in range(len(sizes))
        ]
        self.sizes = list(sizes)
        self.reset()

    def reset(self) -> None:
        self.h = [np.zeros(size, np.float32) for size in self.sizes]

    def __call__(self, x: np.ndarray) -> np.ndarray:
        for layer, params in enumerate(self.layers):
            self.h[layer] = gru_step(x, self.h[layer], *params)
            x = self.h[layer]
        return x


class NumpyPolicy:
    """A deployed policy: `reset()` at a trial's start, then `step(obs)` each control step.

    Attributes:
      header: the file's header (docs/policy_format.md).
      obs_dim, act_dim: observation (36) and action (4) sizes.
      control_hz: the rate the policy was trained at.
      last_phase_reading: a gated actor's reading p = P(first contact made) at the last step
        (None before the first step and for an actor without a gate).
    """

    def __init__(self, header: dict, arrays: dict[str, np.ndarray]):
        self.header = header
        self.obs_dim = int(header["obs_dim"])
        self.act_dim = int(header["act_dim"])
        self.control_hz = float(header.get("control_hz", 1.0))
        self.prev_action = bool(header.get("prev_action", False))
        self._act = _ACTIVATIONS[header.get("activation", "relu")]
        self._offset = arrays["obs_offset"]
        self._scale = arrays["obs_scale"]
        self._actor = _GRUStack(arrays, "actor", header["gru_sizes"])
        self._mlp = [
            (arrays[f"actor/mlp{j}/w"], arrays[f"actor/mlp{j}/b"])
            for j in range(len(header.get("mlp_hidden", [])))
        ]
        self._mean = (arrays["actor/mean/w"], arrays["actor/mean/b"])
        # a gated actor (format version 2): a grasp head, mixed in by the phase reading
        self._gate = None
        if header.get("phase_gate", False):
            self._gate = (arrays["actor/phase_gate/w"], arrays["actor/phase_gate/b"])
            self._grasp_mlp = [
                (arrays[f"actor/grasp/mlp{j}/w"], arrays[f"actor/grasp/mlp{j}/b"])
                for j in range(len(header.get("mlp_hidden", [])))
            ]
            self._grasp_mean = (arrays["actor/grasp/mean/w"], arrays["actor/grasp/mean/b"])
        mapper = header.get("mapper")
        self._mapper = None
        if mapper is not None:
            self._mapper = _GRUStack(arrays, "mapper", mapper["gru_sizes"])
            self._mapper_out = (arrays["mapper/out/w"], arrays["mapper/out/b"])
            self._residual = bool(mapper.get("residual", True))
            self._project = bool(mapper.get("project_rotations", False))
            if self._project and self.obs_dim % 9:
                raise InputError(
                    f"policy: mapper.project_rotations needs 3x3 blocks, obs_dim {self.obs_dim}"
                )
        self.reset()

    @classmethod
    def from_file(cls, path: str | os.PathLike) -> NumpyPolicy:
        """Loads and checks `policy.npz` (refuses another format version or missing arrays)."""
        header, arrays = read_policy_npz(path)
        return cls(header, arrays)

    @property
    def has_mapper(self) -> bool:
        return self._mapper is not None

    def reset(self) -> None:
        """Zeroes every hidden state and the previous action: call at the start of each trial."""
        self._actor.reset()
        if self._mapper is not None:
            self._mapper.reset()
        self._last_action = np.zeros(self.act_dim, np.float32)
        self.last_mapped_obs = None
        self.last_phase_reading = None

    def map_obs(self, obs: np.ndarray) -> np.ndarray:
        """Advances the observation mapper by one step (identity without a mapper).

        Args:
          obs: (obs_dim,) raw observation.

        Returns:
          (obs_dim,) the observation in the simulator's space.
        """
        if self._mapper is None:
            return obs
        w, b = self._mapper_out
        out = self._mapper(obs) @ w + b
        mapped = obs + out if self._residual else out
        return project_rotations(mapped) if self._project else mapped

    def step(self, obs: np.ndarray) -> np.ndarray:
        """One control step.

        Args:
          obs: (obs_dim,) raw observation (four row-major rotation matrices).

        Returns:
          (act_dim,) float32 action in [-1, 1].

        Raises:
          InputError: a wrongly shaped or non-finite observation.
        """
        obs = np.asarray(obs, dtype=np.float32)
        if obs.shape != (self.obs_dim,):
            raise InputError(f"policy: observation shape {obs.shape}, expected ({self.obs_dim},)")
        if not np.all(np.isfinite(obs)):
            raise InputError("policy: observation holds non-finite values")
        mapped = self.map_obs(obs)
        self.last_mapped_obs = mapped
        x = (mapped - self._offset) * self._scale
        if self.prev_action:
            x = np.concatenate([x, self._last_action])
        h = self._actor(x)
        mean = self._head_mean(h, self._mlp, self._mean)
        if self._gate is not None:
            w, b = self._gate
            p = float(_sigmoid(h @ w + b))
            self.last_phase_reading = p
            mean = (1.0 - p) * mean + p * self._head_mean(h, self._grasp_mlp, self._grasp_mean)
        action = np.tanh(mean).astype(np.float32)
        self._last_action = action
        return action

    def _head_mean(self, h: np.ndarray, mlp: list, mean: tuple) -> np.ndarray:
        """An MLP head's pre-squash mean (act_dim,) on the last GRU state h."""
        for w, b in mlp:
            h = self._act(h @ w + b)
        w, b = mean
        return h @ w + b

    def run(self, obs_seq: np.ndarray) -> np.ndarray:
        """Steps through a sequence from the current hidden state (`reset()` first for a trial).

        Args:
          obs_seq: (K, obs_dim) observations.

        Returns:
          (K, act_dim) actions.
        """
        obs_seq = np.asarray(obs_seq, dtype=np.float32)
        if obs_seq.ndim != 2 or obs_seq.shape[1] != self.obs_dim:
            raise InputError(
                f"policy: observation sequence shape {obs_seq.shape}, expected (K, {self.obs_dim})"
            )
        out = np.zeros((len(obs_seq), self.act_dim), np.float32)
        for k, obs in enumerate(obs_seq):
            out[k] = self.step(obs)
        return out
