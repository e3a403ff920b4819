"""Where a result came from: package versions and the source commit (nothing heavy imported)."""

from __future__ import annotations

import importlib.metadata
import os
import platform
import subprocess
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
    """Commit of the source tree (``RESBENCH_GIT_COMMIT`` wins, e.g. inside the Docker image)."""
    if os.environ.get("RESBENCH_GIT_COMMIT"):
        return os.environ["RESBENCH_GIT_COMMIT"]
    here = Path(__file__).resolve().parent
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=here, capture_output=True,
                             text=True, timeout=5)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() or None if out.returncode == 0 else None
