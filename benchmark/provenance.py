"""Where a result came from: package versions and the source commit (nothing heavy imported)."""

from __future__ import annotations

import importlib.metadata
import os
import platform
from pathlib import Path

from resbench import __version__

_VERSIONED = ("numpy", "scipy", "gymnasium", "pybullet", "sapien", "pin", "torch",
              "stable-baselines3", "rsl-rl-lib", "mani-skill")


def package_versions() -> dict[str, str]:
    """Versions of the packages that shape a result (read from metadata, nothing imported)."""
    out = {"python": platform.python_version(), "resbench": __version__}
    for name in _VERSIONED:
        try:
            out[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            out[name] = None
    return out


def git_commit() -> str | None:
    """Commit of the source tree, read from ``.git`` without running git (so every executor and
    the CLI agree); ``RESBENCH_GIT_COMMIT`` wins (e.g. inside the Docker image); else None."""
    if os.environ.get("RESBENCH_GIT_COMMIT"):
        return os.environ["RESBENCH_GIT_COMMIT"]
    git = Path(__file__).resolve().parent.parent / ".git"
    try:
        head = (git / "HEAD").read_text().strip()
        if not head.startswith("ref: "):
            return head or None
        ref = head[5:]
        if (git / ref).exists():
            return (git / ref).read_text().strip()
        for line in (git / "packed-refs").read_text().splitlines():
            if line.endswith(" " + ref):
                return line.split()[0]
    except OSError:
        pass
    return None
