"""Trial logs as replay inputs, and the simulator that replays them (batched, cached).

`load_trials` reads a folder of trial logs (any source: the reality model, the simulator, the
robot) into padded arrays; `Simulator.run` replays chosen trials under chosen effects from the
same initial state (the arm at rest, the object where the log's meta says, or out of reach when
it says nothing), in fixed-size compiled batches, remembering every result it has computed
(the same actions, placement and effects give the same replay).
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field

import jax
import jax.numpy as jnp
import numpy as np

from jaxiil.arm import config as arm_config
from jaxiil.arm.env import BlindGraspEnv
from jaxiil.errors import InputError
from jaxiil.reality import model
from jaxiil.reality import trials as trial_setup
from jaxiil.reality.effect_params import EffectParams
from jaxiil.triallog import read_trials


@dataclass
class TrialSet:
    """Trials as arrays (N trials padded to K steps).

    Attributes:
      actions: (N, K, 4) float32, padded with the last action.
      obs: (N, K, 4, 3, 3) float64 the logged orientations.
      mask: (N, K) bool, True on logged steps.
      object_xy: (N, 2); object_yaw: (N,); has_object: (N,) bool.
      names: file names; sources: meta.source per trial; cfg: the ArmEnvConfig they replay in.
      notes: sentences for the report (e.g. which logs had no object placement).
      meta: each trial's meta.
    """

    actions: np.ndarray
    obs: np.ndarray
    mask: np.ndarray
    object_xy: np.ndarray
    object_yaw: np.ndarray
    has_object: np.ndarray
    names: list[str]
    sources: list[str]
    cfg: arm_config.ArmEnvConfig
    notes: list[str] = field(default_factory=list)
    meta: list[dict] = field(default_factory=list)

    @property
    def n(self) -> int:
        return self.actions.shape[0]

    @property
    def k(self) -> int:
        return self.actions.shape[1]


def _config_of(meta: dict, path: str) -> dict | None:
    cfg = meta.get("config")
    if isinstance(cfg, dict):
        return cfg
    return None


def load_trials(folder, config_override: dict | None = None) -> TrialSet:
    """Read a folder of trial logs into a TrialSet.

    The replay config is the logs' `meta.config` when they carry one (the reality model and the
    simulator do; all must agree), else the reality model's trial setup (`trials.trial_config`)
    with the logs' control rate, said in `notes`.

    Raises:
      InputError: a bad log (named by `jaxiil.triallog`), logs with different configs, or a
        control rate the setup cannot replay.
    """
    logs = read_trials(folder)
    notes: list[str] = []
    cfgs = [_config_of(t["meta"], t["path"]) for t in logs]
    known = [c for c in cfgs if c is not None]
    if config_override is not None:
        cfg = trial_setup.trial_config(config_override.get("overrides"))
        notes.append("replayed in the configuration given on the command line")
    elif known:
        first = known[0]
        for c, t in zip(cfgs, logs, strict=True):
            if c is not None and c != first:
                raise InputError(f"trial log {t['path']}: meta.config differs from the first log's")
        d = arm_config.merge(first, {"sensors": {**first.get("sensors", {}), "raw": True}})
        cfg = arm_config.from_dict(d)
        if len(known) < len(logs):
            notes.append("logs without meta.config are replayed in the config of those with one")
    else:
        cfg = trial_setup.trial_config()
        notes.append(
            "the logs carry no simulator config: replayed in the reality model's trial setup "
            "(docs/reality.md)"
        )
    control_dt = cfg.task.control_dt
    k = max(len(t["t"]) for t in logs)
    if k >= cfg.task.episode_steps:
        cfg = arm_config.from_dict(
            arm_config.merge(arm_config.to_dict(cfg), {"task": {"task_time": (k + 1) * control_dt}})
        )
    n = len(logs)
    actions = np.zeros((n, k, 4), np.float32)
    obs = np.zeros((n, k, 4, 3, 3))
    mask = np.zeros((n, k), bool)
    xy = np.full((n, 2), model.FAR_AWAY, np.float32)
    yaw = np.zeros(n, np.float32)
    has = np.zeros(n, bool)
    for i, t in enumerate(logs):
        ki = len(t["t"])
        dts = np.diff(t["t"])
        if ki > 1 and np.max(np.abs(dts - control_dt)) > 0.25 * control_dt:
            notes.append(
                f"{t['path']}: control steps are {np.median(dts):.3f} s apart, the replay's "
                f"{control_dt:.3f} s; the log is replayed step for step"
            )
        actions[i, :ki] = t["actions"]
        actions[i, ki:] = t["actions"][-1]
        r = t["obs"].reshape(ki, 4, 3, 3)
        obs[i, :ki] = r
        obs[i, ki:] = r[-1]
        mask[i, :ki] = True
        meta = t["meta"]
        if meta.get("object_xy") is not None:
            xy[i] = np.asarray(meta["object_xy"], np.float32)
            yaw[i] = float(meta.get("object_yaw", 0.0))
            has[i] = True
    missing = [logs[i]["path"] for i in range(n) if not has[i]]
    if missing:
        notes.append(
            f"{len(missing)} of {n} logs record no object placement (meta.object_xy): they are "
            "replayed without an object"
        )
    sources = sorted({t["meta"]["source"] for t in logs})
    if "robot" in sources:
        notes.append(
            "robot logs: the orientation filter's yaw is zeroed at calibration, so a constant "
            "per-sensor frame offset to the simulator shows as imu_misalignment"
        )
    return TrialSet(
        actions=actions,
        obs=obs,
        mask=mask,
        object_xy=xy,
        object_yaw=yaw,
        has_object=has,
        names=[str(t["path"]).rsplit("/", 1)[-1] for t in logs],
        sources=[t["meta"]["source"] for t in logs],
        cfg=cfg,
        notes=notes,
        meta=[t["meta"] for t in logs],
    )


def _digest(*arrays) -> str:
    h = hashlib.sha1()
    for a in arrays:
        h.update(np.ascontiguousarray(np.asarray(a)).tobytes())
    return h.hexdigest()


def effects_digest(fx: EffectParams) -> str:
    """A content hash of EffectParams (the simulation cache's key)."""
    return _digest(*jax.tree.leaves(fx))


class Simulator:
    """Replays trials of a TrialSet under effects, in compiled batches of `chunk` trials.

    Args:
      trials: the TrialSet; chunk: trials per compiled batch (a batch is padded to it, so one
        compilation serves every call); progress: a callable(n_done) or None.
    """

    KEEP = ("obs", "r0", "orientations", "raw_true", "contact", "blowup")

    def __init__(self, trials: TrialSet, chunk: int = 6):
        self.trials = trials
        self.chunk = int(chunk)
        self.env = model.nominal_env(BlindGraspEnv(trials.cfg))
        self.cache: dict = {}
        self.runs = 0  # trial replays simulated (not from the cache)
        self._trial_keys = [
            _digest(trials.actions[i], trials.object_xy[i], trials.object_yaw[i])
            for i in range(trials.n)
        ]

    @property
    def sample_dt(self) -> float:
        return self.env.sample_dt

    @property
    def history_length(self) -> int:
        return self.env.history_length

    def run(self, jobs: list[tuple[int, EffectParams]], resettle: bool = True) -> list[dict]:
        """Replay (trial index, effects) jobs; returns one dict of numpy arrays each.

        Each dict: obs (K, 4, 3, 3), r0 (4, 3, 3), orientations (K, S, 4, 3, 3), raw_true
        (K, S, 4, 6), contact (K,), blowup (K,) (as `jaxiil.reality.model.rollout`).
        """
        keys = [(self._trial_keys[i], effects_digest(fx), resettle) for i, fx in jobs]
        todo = [j for j, key in enumerate(keys) if key not in self.cache]
        todo = list(dict.fromkeys(todo))
        seen = set()
        unique = []
        for j in todo:
            if keys[j] not in seen:
                seen.add(keys[j])
                unique.append(j)
        for start in range(0, len(unique), self.chunk):
            part = unique[start : start + self.chunk]
            pad = part + [part[-1]] * (self.chunk - len(part))
            idx = [jobs[j][0] for j in pad]
            fx = model.stack_effects([jobs[j][1] for j in pad])
            t = self.trials
            place = model.Placement(
                xy=jnp.asarray(t.object_xy[idx]), yaw=jnp.asarray(t.object_yaw[idx])
            )
            out = model.batched_rollout(
                self.env,
                fx,
                jnp.asarray(t.actions[idx]),
                place,
                jnp.stack([jax.random.PRNGKey(0)] * self.chunk),
                resettle=resettle,
            )
            out = {k: np.asarray(out[k]) for k in self.KEEP}
            for b, j in enumerate(part):
                res = {k: v[b] for k, v in out.items()}
                res["obs"] = res["obs"].reshape(-1, 4, 3, 3).astype(np.float64)
                self.cache[keys[j]] = res
            self.runs += len(part)
        return [self.cache[key] for key in keys]
