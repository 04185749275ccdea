"""The crash-safe record of a trial: an append-only journal, converted to the trial log at the end.

Every measurement is appended as one JSON line and flushed to the OS at once (and fsync'ed at most
every `fsync_s` seconds), so a crash of this program loses nothing already measured and a power
cut at most the last second. At the end `journal_to_trial` writes the `.npz` trial log
(jaxiil.triallog); `recover_journal` does the same for the journal of a trial that crashed, whose
last line may be cut in half.

Records (`"k"` is the kind; times `t` are seconds from the trial's start):
  `header`: `meta` (dict for the trial log's meta);
  `imu`: `s` sensor, `ts` board timestamp (µs), `a` (3,) m/s², `g` (3,) rad/s;
  `step`: `obs` (36,), `mapped` (36,), `action` (4,), `base` (3,) metres, and for a gated actor
    (policy format version 2) `phase`, its reading P(first contact made) in [0, 1];
  `motor`: `target`, `pos`, `eff`, `vel`, `hw` (n_servos,) and `ok` (n_servos,) bools;
  `lift`: `base` (3,);
  `event`: `kind`, `msg`;
  `end`: `reason`, `stats` (dict).
"""

from __future__ import annotations

import json
import os
import threading
import time
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..triallog import N_IMU, write_trial

KINDS = ("header", "imu", "step", "motor", "lift", "event", "end")


class Journal:
    """Appends records to a journal file; thread-safe.

    Args:
      path: the journal (`*.jsonl`), created; an existing file is refused (no trial overwrites
        another's record).
      fsync_s: fsync at most this often (seconds).
    """

    def __init__(self, path: str | os.PathLike, fsync_s: float = 1.0):
        self.path = Path(path)
        try:
            self._f = open(self.path, "x", encoding="utf-8")  # noqa: SIM115 - closed in close()
        except FileExistsError:
            raise InputError(f"journal {self.path} exists already; choose another name") from None
        except OSError as err:
            raise InputError(f"journal {self.path}: cannot create ({err.strerror})") from None
        self.fsync_s = fsync_s
        self._last_sync = time.monotonic()
        self._lock = threading.Lock()
        self.counts: dict[str, int] = {}

    def write(self, kind: str, /, **fields) -> None:
        """Appends one record and flushes it (`fields` must be JSON-able; arrays are converted)."""
        rec = {"k": kind}
        for key, value in fields.items():
            rec[key] = value.tolist() if isinstance(value, np.ndarray) else value
        line = json.dumps(rec, separators=(",", ":"), default=_json_default) + "\n"
        with self._lock:
            if self._f.closed:
                return
            self._f.write(line)
            self._f.flush()
            self.counts[kind] = self.counts.get(kind, 0) + 1
            now = time.monotonic()
            if now - self._last_sync >= self.fsync_s:
                os.fsync(self._f.fileno())
                self._last_sync = now

    def close(self) -> None:
        with self._lock:
            if not self._f.closed:
                self._f.flush()
                os.fsync(self._f.fileno())
                self._f.close()


def _json_default(value):
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"not JSON-able: {type(value).__name__}")


def read_journal(path: str | os.PathLike) -> tuple[list[dict], int]:
    """Reads a journal, tolerating a cut last line.

    Args:
      path: a journal file.

    Returns:
      (records in order, number of unreadable lines skipped).

    Raises:
      InputError: the file is missing or holds no header record.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"journal {path}: no such file")
    records, bad = [], 0
    with open(path, encoding="utf-8", errors="replace") as f:
        for line in f:
            try:
                rec = json.loads(line)
            except json.JSONDecodeError:
                bad += 1  # a line cut by a crash, or a torn write
                continue
            if isinstance(rec, dict) and rec.get("k") in KINDS:
                records.append(rec)
            else:
                bad += 1
    if not records or records[0]["k"] != "header":
        raise InputError(f"journal {path}: no header record (is it a jaxiil trial journal?)")
    return records, bad


def _stack(rows, key, shape, dtype=np.float64):
    if not rows:
        return np.zeros((0, *shape), dtype)
    return np.asarray([r[key] for r in rows], dtype).reshape(len(rows), *shape)


def _imu_rounds(frames: list[dict]) -> tuple[np.ndarray, np.ndarray]:
    """imu_t (M,) and imu_raw (M, 4, 6): a row each time every sensor has a new sample.

    The row's time is that of the frame completing the round; the row holds each sensor's latest
    sample. The lossless per-frame record is kept beside it (`imu_frame_*`).
    """
    latest = [None] * N_IMU
    fresh = [False] * N_IMU
    times, rows = [], []
    for f in frames:
        s = f["s"]
        if not 0 <= s < N_IMU:
            continue
        latest[s] = list(f["a"]) + list(f["g"])
        fresh[s] = True
        if all(fresh):
            times.append(f["t"])
            rows.append(list(latest))
            fresh = [False] * N_IMU
    return np.asarray(times, float), np.asarray(rows, float).reshape(len(rows), N_IMU, 6)


def journal_to_arrays(records: list[dict]) -> tuple[dict[str, np.ndarray], dict]:
    """The trial log's arrays and meta from journal records.

    Args:
      records: from `read_journal`.

    Returns:
      (arrays for `write_trial`, meta dict).

    Raises:
      InputError: the journal holds no control step.
    """
    by = {k: [r for r in records if r["k"] == k] for k in KINDS}
    meta = dict(by["header"][0].get("meta", {}))
    steps = by["step"]
    if not steps:
        raise InputError("journal holds no control step: nothing to make a trial log of")
    arrays = {
        "t": _stack(steps, "t", ()),
        "actions": _stack(steps, "action", (4,), np.float32),
        "obs": _stack(steps, "obs", (36,), np.float32),
        "base_position": _stack(steps, "base", (3,)),
        "obs_mapped": _stack(steps, "mapped", (36,), np.float32),
    }
    with_phase = sum("phase" in r for r in steps)
    if with_phase == len(steps):
        arrays["phase_reading"] = _stack(steps, "phase", (), np.float32)
    elif with_phase:  # a damaged journal: keep the trial, say what was left out
        meta["phase_reading_dropped"] = f"{with_phase} of {len(steps)} steps carry one"
    frames = by["imu"]
    arrays["imu_t"], arrays["imu_raw"] = _imu_rounds(frames)
    arrays["imu_frame_t"] = _stack(frames, "t", ())
    arrays["imu_frame_sensor"] = np.asarray([f["s"] for f in frames], np.int8)
    arrays["imu_frame_stamp_us"] = np.asarray([f["ts"] for f in frames], np.int64)
    arrays["imu_frame_raw"] = np.asarray(
        [list(f["a"]) + list(f["g"]) for f in frames], float
    ).reshape(len(frames), 6)
    motor = by["motor"]
    n_servo = len(motor[0]["pos"]) if motor else 2
    arrays["motor_t"] = _stack(motor, "t", ())
    for key, name, dtype in (
        ("target", "motor_target", np.int64),
        ("pos", "motor_position", np.int64),
        ("eff", "motor_effort", np.int64),
        ("vel", "motor_velocity", np.int64),
        ("hw", "motor_hardware_error", np.int64),
        ("ok", "motor_ok", bool),
    ):
        arrays[name] = _stack(motor, key, (n_servo,), dtype)
    lift = by["lift"]
    arrays["lift_t"] = _stack(lift, "t", ())
    arrays["lift_base_position"] = _stack(lift, "base", (3,))
    events = by["event"]
    arrays["event_t"] = _stack(events, "t", ())
    arrays["event_kind"] = np.asarray([e["kind"] for e in events], dtype=str)
    arrays["event_message"] = np.asarray([e.get("msg", "") for e in events], dtype=str)
    end = by["end"]
    meta["complete"] = bool(end)
    if end:
        meta["end_reason"] = end[-1].get("reason")
        meta["stats"] = end[-1].get("stats", {})
    return arrays, meta


def journal_to_trial(journal: str | os.PathLike, out: str | os.PathLike, **meta_extra) -> Path:
    """Converts a journal (complete or cut short) into a checked `.npz` trial log.

    Args:
      journal: the journal file.
      out: the trial log to write (atomically).
      **meta_extra: added to the meta (e.g. `recovered=True`).

    Returns:
      The trial log's path.
    """
    records, bad = read_journal(journal)
    arrays, meta = journal_to_arrays(records)
    meta.update(meta_extra)
    if bad:
        meta["journal_lines_skipped"] = bad
    return write_trial(out, meta=meta, **arrays)


def recover_journal(journal: str | os.PathLike, out: str | os.PathLike | None = None) -> Path:
    """The trial log of a crashed trial from its journal (default: beside it, `.npz`)."""
    journal = Path(journal)
    out = Path(out) if out is not None else journal.with_suffix(".npz")
    return journal_to_trial(journal, out, recovered=True)
