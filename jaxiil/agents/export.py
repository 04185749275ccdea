"""Export a trained actor to the numpy policy file of docs/policy_format.md.

`policy_arrays(params, network)` maps the flax actor parameters to the documented arrays: the
actor's GRU layers (`jaxiil.agents.networks.GRUCell`) already hold `w_x`, `b_x`, `w_h`, `b_hn`
in the documented layout (gates r, z, n); the `mlp{j}`, `mean`, `log_std` Dense layers become
(w, b) = (kernel, bias). A gated actor (`iil.phase_gate`) also gives its phase head and its
grasp head (format version 2).
`export_policy(run_dir, out_path)` reads a run's newest checkpoint and writes the file with
`jaxiil.deploy.policy_format.write_policy_npz` (checked, atomic), with the run's observation
mapper (`mapper.npz`, `jaxiil.reality.mapper`) in the `mapper` entry and `mapper/...` arrays
when the run has one.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from jaxiil import __version__
from jaxiil.agents import phase_gate, phase_reading
from jaxiil.errors import InputError


def policy_arrays(params: Any, network: dict[str, Any]) -> dict[str, np.ndarray]:
    """The documented float32 arrays of an actor.

    Args:
        params: the actor's flax parameters (`{"params": {"gru0": ..., "mean": ...}}`).
        network: the network config (network.json): obs_dim, gru_sizes, mlp_hidden, ...

    Returns:
        key -> array, with identity observation scaling (`obs_offset` 0, `obs_scale` 1): the
        learner trains on raw observations.
    """
    p = params["params"] if "params" in params else params
    f32 = lambda x: np.asarray(x, np.float32)  # noqa: E731
    obs_dim = int(network["obs_dim"])
    arrays = {
        "obs_offset": np.zeros(obs_dim, np.float32),
        "obs_scale": np.ones(obs_dim, np.float32),
    }
    for layer in range(len(network["gru_sizes"])):
        cell = p[f"gru{layer}"]
        for name in ("w_x", "b_x", "w_h", "b_hn"):
            arrays[f"actor/gru{layer}/{name}"] = f32(cell[name])
    names = phase_gate.head_names(len(network["mlp_hidden"]))
    heads = [("actor", p)]
    if is_gated(params):
        # the gated actor (iil.phase_gate): the phase head, whose reading is the gate, and the
        # grasp head (the phase head of an ungated actor is training-only and left out)
        reader = params[phase_reading.COLLECTION]
        arrays["actor/phase_gate/w"] = f32(reader["kernel"])
        arrays["actor/phase_gate/b"] = f32(reader["bias"])
        heads.append(("actor/grasp", params[phase_gate.COLLECTION]))
    for prefix, tree in heads:
        for name in names:
            arrays[f"{prefix}/{name}/w"] = f32(tree[name]["kernel"])
            arrays[f"{prefix}/{name}/b"] = f32(tree[name]["bias"])
    return arrays


def is_gated(params: Any) -> bool:
    """Whether actor parameters carry a grasp head gated by the phase reading."""
    return isinstance(params, dict) and phase_gate.COLLECTION in params


def policy_header(network: dict[str, Any], source: dict[str, Any]) -> dict[str, Any]:
    """The documented header of an actor without observation mapper."""
    return {
        "obs_dim": int(network["obs_dim"]),
        "act_dim": int(network["act_dim"]),
        "gru_sizes": [int(h) for h in network["gru_sizes"]],
        "mlp_hidden": [int(h) for h in network["mlp_hidden"]],
        "activation": network["activation"],
        "prev_action": bool(network["prev_action"]),
        "mapper": None,
        "control_hz": float(network.get("control_hz", 1.0)),
        "source": source,
    }


# stage directories in the order export prefers them: a fine-tuned policy (jaxiil gap adapt)
# over the IIP over the exploration policy
STAGE_DIRS = ("finetune", "iil", "exploration")
MAPPER_FILE = "mapper.npz"  # a run directory's observation mapper, exported with its actor


def _pick_stage(run_dir: Path, stage: str | None) -> str:
    stages = [stage] if stage else list(STAGE_DIRS)
    for s in stages:
        ckpts = run_dir / s / "checkpoints"
        if ckpts.is_dir() and any(p.name.isdigit() for p in ckpts.iterdir()):
            return s
    raise InputError(f"{run_dir}: no checkpoint of stage {' or '.join(stages)} to export")


def mapper_entry(mapper_path: str | Path) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """The header's `mapper` entry and the `mapper/...` arrays of a mapper file."""
    from jaxiil.reality.mapper import load_mapper, mapper_arrays

    spec, params, _ = load_mapper(mapper_path)
    return spec.header(), mapper_arrays(params)


def _refuse_oracle(run_dir: Path) -> None:
    """A policy that was given the privileged phase (`sensors.phase_oracle`) cannot run blind:
    refuses to export one (the arm config read from the run's recorded copy of its file)."""
    from jaxiil.agents import env_files
    from jaxiil.agents.config import config_from_dict
    from jaxiil.arm.register import NAMES, arm_env_config

    path = run_dir / "config.json"
    if not path.is_file():
        return
    cfg = config_from_dict(json.loads(path.read_text()))
    if cfg.env.name not in NAMES:
        return
    options = dict(cfg.env.kwargs)
    file = options.pop("config", None)
    if file is not None:
        file = env_files.recorded_copy(run_dir, file)
    if arm_env_config(file, **options).sensors.phase_oracle:
        raise InputError(
            f"{run_dir}: trained with sensors.phase_oracle (the privileged phase in its input), "
            "a diagnostic no robot can feed; it is not exported"
        )


def export_policy(
    run_dir: str | Path,
    out_path: str | Path,
    stage: str | None = None,
    mapper: str | Path | None = None,
    include_mapper: bool = True,
    average_last: int = 1,
    moving: bool = False,
) -> Path:
    """Write the newest actor of a run as policy.npz, with its observation mapper if any.

    The actor is the run's fine-tuned one if any, else its iil stage's, else exploration's
    (or `stage`'s). The mapper is `mapper` if given, else the run's `mapper.npz` if present
    (`jaxiil gap adapt` writes one); `include_mapper=False` leaves it out. `average_last` > 1
    writes the mean of the weights of the newest `average_last` checkpoints instead
    (`checkpoint.average_actors`); the header's `source.steps` then lists them. `moving`
    writes the actor's moving average the checkpoint saved (`sac.actor_average_decay`) in
    place of its actor (`source.moving_average` true).

    Raises:
        InputError: no run or checkpoint there, a feedforward actor (the deployed format is
            recurrent), a run trained with the phase oracle, a mapper of another
            observation size, fewer than `average_last` checkpoints kept, or `moving` and a
            checkpoint that holds no moving average.
    """
    from jaxiil.agents.checkpoint import average_actors
    from jaxiil.deploy.policy_format import write_policy_npz

    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise InputError(f"run directory {run_dir} does not exist")
    stage = _pick_stage(run_dir, stage)
    net_path = run_dir / stage / "network.json"
    if not net_path.exists():
        raise InputError(f"{net_path} is missing: not a jaxiil run directory")
    network = json.loads(net_path.read_text())
    if not network["gru_sizes"]:
        raise InputError(
            f"{run_dir}: the actor is feedforward (gru_sizes: []); "
            "docs/policy_format.md holds recurrent actors only"
        )
    _refuse_oracle(run_dir)
    params, steps = average_actors(run_dir / stage / "checkpoints", average_last, moving=moving)
    source = {"run": str(run_dir), "stage": stage, "step": steps[-1], "jaxiil": __version__}
    if len(steps) > 1:
        source["steps"] = steps
    if moving:
        source["moving_average"] = True
    header = policy_header(network, source)
    if is_gated(params):
        header["phase_gate"] = True  # format version 2
    arrays = policy_arrays(params, network)
    if mapper is None and include_mapper and (run_dir / MAPPER_FILE).is_file():
        mapper = run_dir / MAPPER_FILE
    if mapper is not None and include_mapper:
        entry, mapper_arrs = mapper_entry(mapper)
        d = mapper_arrs["mapper/out/b"].shape[0]
        if d != header["obs_dim"]:
            raise InputError(
                f"mapper {mapper} maps {d} observations, the policy takes {header['obs_dim']}"
            )
        header["mapper"] = entry
        source["mapper"] = str(mapper)
        arrays.update(mapper_arrs)
    return write_policy_npz(Path(out_path), header, arrays)
