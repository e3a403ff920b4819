"""Atomic file writes: a reader sees the old file or the whole new one, never a partial one.

Lives in ``resbench.core``, which every layer imports, because every package writes results,
datasets or checkpoints; all of them use this one function.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path
from typing import IO, Iterator

TEMP_PREFIX = "."
TEMP_SUFFIX = ".tmp"
"""Temp files are ``.<name>.<random>.tmp`` beside the target (sweeps clean up stale ones)."""


def fsync_path(path: Path | str) -> None:
    """fsync a file, or a directory (after a rename in it), by path."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


@contextlib.contextmanager
def atomic_path(path: Path | str) -> Iterator[Path]:
    """A temp file's path beside ``path`` for a writer that opens files by name (h5py, a copy);
    when the block ends without error the temp file is fsynced and renamed over ``path`` and
    the directory fsynced; on error it is removed and the error re-raised."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f"{TEMP_PREFIX}{path.name}.", suffix=TEMP_SUFFIX,
                               dir=path.parent)
    os.close(fd)
    try:
        yield Path(tmp)
        fsync_path(tmp)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
    fsync_path(path.parent)


@contextlib.contextmanager
def atomic_write(path: Path | str, mode: str = "w", newline: str | None = None) -> Iterator[IO]:
    """Open a temp file beside ``path``; on success fsync it, rename it over ``path`` and fsync
    the directory; on error remove it and re-raise."""
    if mode not in ("w", "wb"):
        raise ValueError(f"mode must be 'w' or 'wb', got {mode!r}")
    with atomic_path(path) as tmp, open(tmp, mode,
                                        **({} if mode == "wb" else {"newline": newline})) as f:
        yield f
