"""The record sets of a trained run (`jaxiil eval --run DIR`, `jaxiil analyze --run DIR`).

Each set is rolled out by `rollout` and saved under `<out>/records/<name>.npz`; a later command
on the same folder reuses a saved set whose `meta.rollout` (run, stage, checkpoint, object,
placements) is the one it needs, so `analyze` after `eval` rolls nothing out twice.
"""

from __future__ import annotations

import os
import re
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from jaxiil.analysis.records import EpisodeRecords, load_records, save_records
from jaxiil.errors import InputError


@dataclass(frozen=True)
class RolloutSpec:
    """How the episodes of a record set are placed and judged.

    Attributes:
      grid: (nx, ny) object-placement cells over the object region.
      seeds: episodes per cell (different placements inside the cell, yaws, seeds).
      seed: base seed of the placement keys (shared by all policies: paired comparisons).
      chunk: episodes per compiled call (bounds memory).
      wrap_turns: turns around the object after the encounter that count as a wrap.
    """

    grid: tuple[int, int] = (6, 6)
    seeds: int = 4
    seed: int = 0
    chunk: int = 64
    wrap_turns: float = 0.5


def _range(configured, fixed: float | None) -> tuple[float, float]:
    """[lo, hi] of a quantity: `fixed` for every episode, else the config's value or range."""
    if fixed is not None:
        return (float(fixed), float(fixed))
    if isinstance(configured, list | tuple):
        return (float(configured[0]), float(configured[1]))
    return (float(configured), float(configured))


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9.=-]+", "_", text).strip("_")


class RunRecords:
    """Builds (or reuses) record sets under `out_dir/records` for one or more runs.

    Args:
      out_dir: the output folder of the command.
      fresh: roll everything out again even where a matching saved set exists.
      log: progress messages.
    """

    def __init__(
        self,
        out_dir: str | os.PathLike,
        fresh: bool = False,
        log: Callable[[str], None] | None = None,
    ):
        self.dir = Path(out_dir) / "records"
        self.fresh = fresh
        self.log = log or (lambda message: None)
        self._envs: dict[Any, Any] = {}
        self._policies: dict[Any, Any] = {}

    def _env(self, stage, shape: str | None):
        key = (str(stage.run_dir), shape)
        if key not in self._envs:
            self._envs[key] = stage.env(shape)
        return self._envs[key]

    def _policy(self, stage, env):
        key = (env, stage.cfg.network)
        if key not in self._policies:
            self._policies[key] = stage.policy(env)
        return self._policies[key]

    def _cached(
        self, path: Path, rollout_meta: dict, checkpoint: Path | None = None
    ) -> EpisodeRecords | None:
        """The saved set at `path` if its meta is `rollout_meta` and it is newer than the
        `checkpoint` folder it rolled out: a run trained again in place (a branch, a step
        deleted and retrained) writes a checkpoint of the same step, which the meta alone
        cannot tell from the old one."""
        if self.fresh or not path.is_file():
            return None
        if checkpoint is not None and checkpoint.is_dir():
            if path.stat().st_mtime < checkpoint.stat().st_mtime:
                self.log(f"{path} is older than {checkpoint}: rolling out again")
                return None
        try:
            records = load_records(path)
        except InputError:
            return None
        # json round trip: tuples become lists in the saved meta
        import json

        if records.meta.get("rollout") == json.loads(json.dumps(rollout_meta)):
            self.log(f"reusing {path}")
            return records
        return None

    def episodes(
        self,
        stage,
        spec: RolloutSpec,
        step: int | None = None,
        shape: str | None = None,
        radius: float | None = None,
        mass: float | None = None,
        scripted: str | None = None,
        seeds: int | None = None,
    ) -> EpisodeRecords:
        """The record set of one policy and condition.

        Args:
          stage: a `rollout.TrainedStage` (its env and, unless scripted, its actor).
          spec: placements and judgement.
          step: checkpoint (default: the stage's newest).
          shape: object shape (default: the run's).
          radius, mass: object radius (m) / mass (kg) fixed for every episode (default: the
            run's, ranges kept).
          scripted: "raster" for the raster-scan baseline instead of the actor.
          seeds: episodes per cell (default: spec.seeds).
        """
        from jaxiil.analysis import rollout as ro

        env = self._env(stage, shape)
        ocfg = env.config.object
        step = None if scripted else (stage.steps[-1] if step is None else step)
        average = 1 if scripted else stage.average  # checkpoints averaged into the actor
        moving = not scripted and stage.moving  # the checkpoints' moving averages of the actor
        seeds = spec.seeds if seeds is None else seeds
        r_range, m_range = _range(ocfg.radius, radius), _range(ocfg.mass, mass)
        region = (*ocfg.region_x, *ocfg.region_y)
        policy_label = "raster" if scripted else stage.name
        rollout_meta = {
            "run": None if scripted else str(stage.run_dir.resolve()),
            "stage": None if scripted else stage.stage,
            "step": step,
            # the mean of the kept actors ending at `step`; absent for one checkpoint alone, so
            # record sets saved before averaging existed still match
            **({"average": average} if average > 1 else {}),
            **({"moving_average": True} if moving else {}),
            "shape": ocfg.shape,
            "radius": list(r_range),
            "mass": list(m_range),
            "env": stage.cfg.env.kwargs if scripted else None,
            **{k: v for k, v in asdict(spec).items() if k != "chunk"},
            "seeds": seeds,
        }
        name = _slug(
            f"{policy_label}_{ocfg.shape}_r{r_range[0]:g}-{r_range[1]:g}"
            f"_m{m_range[0]:g}-{m_range[1]:g}_step{step}"
            f"{f'avg{average}' if average > 1 else ''}"
            f"{'ema' if moving else ''}"
            f"_g{spec.grid[0]}x{spec.grid[1]}"
            f"_s{seeds}"
        )
        path = self.dir / f"{name}.npz"
        newest = None if scripted else stage.checkpoint_dir / str(step)
        cached = self._cached(path, rollout_meta, newest)
        if cached is not None:
            return cached
        placements = ro.grid_placements(region, spec.grid, seeds, r_range, m_range, spec.seed)
        if scripted == "raster":
            policy, params = ro.raster_scan(env), None
        elif scripted is None:
            policy, params = self._policy(stage, env), stage.params(step)
        else:
            raise InputError(f"unknown scripted policy {scripted!r}")
        self.log(f"rolling out {policy_label} ({ocfg.shape}, step {step}): {placements.n} episodes")
        out = ro.rollout(env, policy, params, placements, chunk=spec.chunk, log=self.log)
        meta = {
            "policy": policy_label,
            "object": ocfg.shape,
            "checkpoint_step": step,
            "control_hz": float(env.config.task.control_hz),
            "workspace": list(region),
            "grid": list(spec.grid),
            "object_radius": float(sum(r_range) / 2),
            "object_mass": float(sum(m_range) / 2),
            "seeds_per_cell": seeds,
            "rollout": rollout_meta,
            "source": "sim",
        }
        records = ro.to_records(out, placements, meta, spec.wrap_turns)
        self.dir.mkdir(parents=True, exist_ok=True)
        save_records(records, path)
        return records
