"""Shared test helpers for tests/deploy: a random policy file in the export format, numpy only."""

from __future__ import annotations

import numpy as np

from jaxiil.deploy.policy_format import expected_shapes, write_policy_npz


def random_policy(path, gru=(16, 16), mlp=(16,), mapper=None, seed=0, control_hz=1.0):
    """Writes a random policy.npz (numpy only) and returns its path.

    Args:
      path: file to write.
      gru, mlp: layer sizes.
      mapper: None, or the mapper's GRU sizes (residual).
      seed: numpy seed for the weights.
      control_hz: the header's control rate.
    """
    header = {
        "obs_dim": 36,
        "act_dim": 4,
        "gru_sizes": list(gru),
        "mlp_hidden": list(mlp),
        "activation": "relu",
        "prev_action": False,
        "mapper": None if mapper is None else {"gru_sizes": list(mapper), "residual": True},
        "control_hz": control_hz,
        "source": {"run": "test", "step": 0, "jaxiil": "0.1.0"},
    }
    rng = np.random.default_rng(seed)
    arrays = {
        k: rng.normal(0, 0.5, shape).astype(np.float32) for k, shape in expected_shapes(
            {"format": "jaxiil-policy", "version": 1, **header}
        ).items()
    }
    arrays["obs_scale"] = np.ones(36, np.float32)
    return write_policy_npz(path, header, arrays)
