"""Atomic file writes: a reader sees the old file or the whole new one, never a partial one.

Lives in the lowest layer (``resbench.tasks``) because every package writes results, datasets or
checkpoints; all of them use this one function.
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


@contextlib.contextmanager
def atomic_write(path: Path | str, mode: str = "w", newline: str | None = None) -> Iterator[IO]:
    """Open a temp file beside ``path``; on success fsync it, rename it over ``path`` and fsync
    the directory; on error remove it and re-raise."""
    if mode not in ("w", "wb"):
        raise ValueError(f"mode must be 'w' or 'wb', got {mode!r}")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f"{TEMP_PREFIX}{path.name}.", suffix=TEMP_SUFFIX,
                               dir=path.parent)
    try:
        with os.fdopen(fd, mode, **({} if mode == "wb" else {"newline": newline})) as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
    dfd = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(dfd)
    finally:
        os.close(dfd)
