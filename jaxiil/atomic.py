"""Atomic file writes: a reader never sees half a file, a crash leaves the old one intact."""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator


@contextlib.contextmanager
def atomic_path(path: str, suffix: str = "") -> Iterator[str]:
    """Yield a temporary path in the same directory; move it onto `path` on success."""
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


def save_npz(path: str, **arrays) -> None:
    """numpy.savez_compressed, atomically."""
    import numpy as np

    with atomic_path(path, ".npz") as tmp:
        np.savez_compressed(tmp, **arrays)
