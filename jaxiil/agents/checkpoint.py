"""Checkpoints with orbax: the whole train state (to resume bit for bit) and the actor (to export).

Layout of a stage directory:

    <stage>/checkpoints/<iteration>/{state,actor}   orbax; written to a temporary directory and
                                                    renamed when complete, so a run killed at
                                                    any moment (kill -9 included) leaves only
                                                    complete checkpoints behind
    <stage>/checkpoints/<iteration>/average         the actor's moving average, where the run
                                                    keeps one (`sac.actor_average_decay`)
    <stage>/network.json                            the network config (for export and eval)

The state is saved as its flat list of leaves (the tree structure comes back from a freshly
initialised state of the same config), which keeps orbax away from the custom pytree nodes
(flax struct dataclasses, optax states) and restores PRNG keys exactly.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import jax
import orbax.checkpoint as ocp

from jaxiil.atomic import atomic_open
from jaxiil.errors import InputError


def write_json_atomic(path: str | Path, obj: Any) -> None:
    """Write JSON to a temporary file beside `path`, then rename it over `path`."""
    with atomic_open(path, "w", fsync=True) as f:
        json.dump(obj, f, indent=2, sort_keys=True)


def _flat(state: Any) -> dict[str, Any]:
    """The state's leaves by index, empty ones left out: orbax refuses to save an array of size
    0 (the collector's burn-in tail without a burn-in, `replay.burn_in: 0`), and an empty
    array holds nothing to restore; `restore` takes those from the template."""
    leaves = jax.tree.leaves(state)
    return {f"leaf{i:05d}": leaf for i, leaf in enumerate(leaves) if _size(leaf)}


def _size(leaf: Any) -> int:
    shape = getattr(leaf, "shape", ())
    return int(math.prod(shape))


class Checkpointer:
    """Keeps the last `keep` checkpoints of a stage in `directory`."""

    def __init__(self, directory: str | Path, keep: int):
        self.directory = Path(directory).absolute()
        options = ocp.CheckpointManagerOptions(
            max_to_keep=keep, create=True, enable_async_checkpointing=False
        )
        self._manager = ocp.CheckpointManager(self.directory, options=options)

    def latest_step(self) -> int | None:
        """The iteration of the newest complete checkpoint, or None."""
        return self._manager.latest_step()

    def all_steps(self) -> list[int]:
        return list(self._manager.all_steps())

    def save(self, step: int, state: Any, actor_params: Any, average: Any = None) -> None:
        """Save the train state and the actor parameters (and the actor's moving average,
        unless None) under `step` (blocks until written)."""
        items = {
            "state": ocp.args.StandardSave(_flat(state)),
            "actor": ocp.args.StandardSave(actor_params),
        }
        if average is not None:
            items["average"] = ocp.args.StandardSave(average)
        self._manager.save(step, args=ocp.args.Composite(**items), force=True)
        self._manager.wait_until_finished()

    def restore(self, step: int, like: Any) -> Any:
        """The state saved under `step`, with the structure (and shardings) of `like`."""
        leaves, treedef = jax.tree.flatten(like)
        abstract = {
            f"leaf{i:05d}": ocp.utils.to_shape_dtype_struct(x)
            for i, x in enumerate(leaves)
            if _size(x)
        }
        try:
            restored = self._manager.restore(
                step, args=ocp.args.Composite(state=ocp.args.StandardRestore(abstract))
            )["state"]
            values = [restored.get(f"leaf{i:05d}", x) for i, x in enumerate(leaves)]
            for got, want in zip(values, leaves, strict=True):
                if got.shape != want.shape:
                    raise ValueError(f"a leaf of shape {got.shape} where {want.shape} belongs")
        except (ValueError, KeyError, TypeError) as e:
            # a state saved by another version of the code (its env or learner state changed:
            # session 8 gave the arm env's tendons a per-segment channel state), not a fault of
            # the files; the actor, saved apart, still loads
            raise InputError(
                f"{self.directory}/{step}: the saved train state does not fit this version's "
                f"({len(leaves)} leaves expected; {e}). It was written by another version of "
                "jaxiil: its actor still loads (eval, export, gap adapt), but resuming the run "
                "needs the version that wrote it or a fresh run"
            ) from None
        return jax.tree.unflatten(treedef, values)

    def close(self) -> None:
        self._manager.close()


def restore_actor(
    directory: str | Path, step: int | None = None, moving: bool = False
) -> tuple[Any, int]:
    """The actor parameters of a stage's checkpoint (newest if `step` is None), and the step.

    `moving`: the actor's moving average saved with it (`sac.actor_average_decay`) instead.

    Raises:
        FileNotFoundError: no complete checkpoint in `directory`.
        InputError: `moving`, and the checkpoint holds no moving average.
    """
    directory = Path(directory).absolute()
    if not directory.is_dir():
        raise FileNotFoundError(f"no checkpoint directory {directory}")
    manager = _reader(directory)
    try:
        step = manager.latest_step() if step is None else step
        if step is None:
            raise FileNotFoundError(f"no complete checkpoint in {directory}")
        item = "average" if moving else "actor"
        if moving and not (directory / str(step) / item).is_dir():
            raise InputError(
                f"{directory}/{step} holds no moving average of the actor: the run was trained "
                "without sac.actor_average_decay (leave out --moving-average)"
            )
        restored = manager.restore(
            step, args=ocp.args.Composite(**{item: ocp.args.StandardRestore()})
        )
        return restored[item], int(step)
    finally:
        manager.close()


def average_actors(
    directory: str | Path, last: int, upto: int | None = None, moving: bool = False
) -> tuple[Any, list[int]]:
    """The mean of the actor parameters over the `last` kept checkpoints ending at `upto`.

    The newest checkpoint of a run is one draw from an actor that keeps moving: on the
    touch-graze runs neighbouring checkpoints (125 iterations apart) lift from 1 to 24 of the
    same 143 grid episodes. Averaging the weights of the end of training (stochastic weight
    averaging, Izmailov et al. 2018, arXiv:1803.05407) gives one actor in the middle of that
    wandering; docs/results.md, session 21, measures what it is worth here. The checkpoints
    averaged are those the run kept (`loop.keep_checkpoints`), with their own spacing
    (`loop.checkpoint_every`).

    Args:
      directory: a stage's checkpoint directory.
      last: how many kept checkpoints to average (1: that checkpoint alone).
      upto: the newest step of the window (default: the newest kept).
      moving: average the checkpoints' moving averages of the actor (`restore_actor`).

    Returns:
      (params, steps): the averaged actor (each leaf the mean of its values, in its dtype)
      and the steps averaged, oldest first.

    Raises:
      InputError: `last` < 1, `upto` not kept, fewer than `last` checkpoints kept up to it, or
        `moving` and a checkpoint without a moving average.
    """
    if last < 1:
        raise InputError(f"average over the last {last} checkpoints: expected 1 or more")
    directory = Path(directory).absolute()
    kept = _kept_steps(directory)
    upto = kept[-1] if upto is None else upto
    if upto not in kept:
        raise InputError(f"{directory}: no checkpoint {upto}; kept: {', '.join(map(str, kept))}")
    window = [s for s in kept if s <= upto][-last:]
    if len(window) < last:
        raise InputError(
            f"{directory}: {last} checkpoints to average up to {upto}, but only "
            f"{len(window)} kept ({', '.join(map(str, window))}); train with a larger "
            "loop.keep_checkpoints or average fewer"
        )
    actors = [restore_actor(directory, s, moving)[0] for s in window]
    if last == 1:
        return actors[0], window
    # the mean of float32 leaves is taken in float32 (a few checkpoints: no precision to lose)
    # and kept in each leaf's dtype
    params = jax.tree.map(
        lambda *leaves: (sum(leaves[1:], leaves[0]) / len(leaves)).astype(leaves[0].dtype), *actors
    )
    return params, window


def _reader(directory: Path) -> ocp.CheckpointManager:
    """A manager that reads `directory` and never writes to it (close it after use)."""
    return ocp.CheckpointManager(
        directory,
        options=ocp.CheckpointManagerOptions(create=False, enable_async_checkpointing=False),
    )


def _kept_steps(directory: Path) -> list[int]:
    """The steps of the complete checkpoints in `directory`, oldest first."""
    if not directory.is_dir():
        raise InputError(f"no checkpoint directory {directory}")
    manager = _reader(directory)
    try:
        steps = sorted(int(s) for s in manager.all_steps())
    finally:
        manager.close()
    if not steps:
        raise InputError(f"no complete checkpoint in {directory}")
    return steps
