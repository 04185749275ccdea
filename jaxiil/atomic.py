"""Atomic file writes: a reader never sees half a file, a crash leaves the old one intact.

Standard library only, so the numpy-only deploy path and the trial-log module use it too.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from typing import IO, Any


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, suffix: str = "") -> Iterator[str]:
    """Yield a temporary path in the same directory; move it onto `path` on success.

    The temporary file keeps `path`'s extension (or `suffix`), so writers that choose a format
    by extension (matplotlib, imageio) write the right one. On an error it is removed.
    """
    path = os.fspath(path)
    directory = os.path.dirname(os.path.abspath(path))
    os.makedirs(directory, exist_ok=True)
    fd, tmp = tempfile.mkstemp(
        dir=directory, prefix=".tmp-", suffix=suffix or os.path.splitext(path)[1]
    )
    os.close(fd)
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


@contextlib.contextmanager
def atomic_open(
    path: str | os.PathLike, mode: str = "w", fsync: bool = False, **kwargs: Any
) -> Iterator[IO]:
    """`open(path, mode)` whose content appears at `path` only once the block succeeds.

    With `fsync`, the data reach the disk before the rename (logs that must survive a
    power cut).
    """
    with atomic_path(path) as tmp:
        with open(tmp, mode, **kwargs) as f:
            yield f
            if fsync:
                f.flush()
                os.fsync(f.fileno())


def save_npz(path: str, **arrays) -> None:
    """numpy.savez_compressed, atomically."""
    import numpy as np

    with atomic_path(path, ".npz") as tmp:
        np.savez_compressed(tmp, **arrays)
