"""Shared test helpers for tests/deploy: a random policy file in the export format, numpy only."""

from __future__ import annotations

import numpy as np

from jaxiil.deploy.policy_format import expected_shapes, write_policy_npz


def random_policy(path, gru=(16, 16), mlp=(16,), mapper=None, seed=0, control_hz=1.0, gate=False):
    """Writes a random policy.npz (numpy only) and returns its path.

    Args:
      path: file to write.
      gru, mlp: layer sizes.
      mapper: None, or the mapper's GRU sizes (residual).
      seed: numpy seed for the weights.
      control_hz: the header's control rate.
      gate: a gated actor (format version 2: a grasp head mixed in by the phase reading).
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
        **({"phase_gate": True} if gate else {}),
    }
    version = 2 if gate else 1
    rng = np.random.default_rng(seed)
    arrays = {
        k: rng.normal(0, 0.5, shape).astype(np.float32)
        for k, shape in expected_shapes(
            {"format": "jaxiil-policy", "version": version, **header}
        ).items()
    }
    arrays["obs_scale"] = np.ones(36, np.float32)
    return write_policy_npz(path, header, arrays)


def dry_run_config(
    path, imu_port, dxl_port, duration=2.0, control_hz=2.0, imu_extra=None, **trial_extra
):
    """Writes a robot YAML for emulated devices and a dry-run base, short and fast; returns path.

    The servos' packet timeout, the IMU stall timeout and the calibration's length are generous:
    the emulators are threads of the test process, which shares two cores with another test
    worker (a 0.5 s stall timeout once tripped before the first frame in CI).
    """
    import yaml

    trial = {
        "duration_s": duration,
        "control_hz": control_hz,
        "calibration_s": 1.0,
        "out_dir": str(path.parent),
        "lift": {"height_m": 0.05, "duration_s": 0.4, "hold_s": 0.2},
        **trial_extra,
    }
    servo = {"center": 2048, "ticks_per_unit": 600, "min_position": 1200, "max_position": 2900}
    cfg = {
        "trial": trial,
        "imu": {
            "port": imu_port,
            "baudrate": 115200,
            "stall_timeout_s": 1.0,
            "calibration_min_samples": 10,
            **(imu_extra or {}),
        },
        "motors": {
            "port": dxl_port,
            "baudrate": 1000000,
            "send_hz": 5.0,
            "packet_timeout_ms": 250.0,
            "max_missed": 2,
            "servos": [{"id": 1, **servo}, {"id": 2, **servo, "ticks_per_unit": -600}],
        },
        "base": {"adapter": "dry-run", "mode": "velocity", "max_speed_m_s": 0.05},
    }
    path.write_text(yaml.safe_dump(cfg))
    return path
