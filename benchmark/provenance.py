"""Where a result came from: the code identity of a record (nothing heavy imported).

``code_identity()`` is stored in every record::

    {"resbench": "0.1.0",               # package version
     "source_hash": "…16 hex…",         # SHA-256 over the .py files of resbench, resbench.core,
                                        # resbench.tasks and resbench.baselines (path + bytes)
     "git_commit": "…" | null,          # commit of the checkout, if there is one
     "git_dirty": true | false | null,  # uncommitted changes to tracked files (null: unknown)
     "versions": {package: version}}    # python, engines and the libraries that shape results

A record is *current* when its ``source_hash`` and ``versions`` equal today's (``same_code``): the
source hash is what the code is, whether committed or not, so a dirty tree is told apart from the
commit it started from, and a commit that does not touch the package leaves records current. The
commit and the dirty flag are kept to say where a number came from. A record made by other code
is current too when its fingerprint replayed the same under today's (``equivalent_code``,
``resbench.results.fingerprint``): a change that alters no number costs no rerun.
"""

from __future__ import annotations

import functools
import hashlib
import importlib.metadata
import importlib.util
import os
import platform
import subprocess
from pathlib import Path

from resbench import __version__

_VERSIONED = ("numpy", "scipy", "gymnasium", "pybullet", "sapien", "pin", "torch",
              "stable-baselines3", "rsl-rl-lib", "mani-skill", "scikit-learn")
_PACKAGES = ("resbench", "resbench.core", "resbench.tasks", "resbench.baselines")
"""The packages whose source makes a record (the leaderboard only reads records)."""


def package_versions() -> dict[str, str | None]:
    """Versions of the packages that shape a result (read from metadata, nothing imported)."""
    out: dict[str, str | None] = {"python": platform.python_version(), "resbench": __version__}
    for name in _VERSIONED:
        try:
            out[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            out[name] = None
    return out


def _package_dirs() -> list[Path]:
    dirs = []
    for name in _PACKAGES:
        spec = importlib.util.find_spec(name)
        if spec is not None and spec.submodule_search_locations:
            dirs.extend(Path(p) for p in spec.submodule_search_locations)
    return sorted(set(dirs))


@functools.lru_cache(maxsize=1)
def source_hash() -> str:
    """SHA-256 (16 hex digits) over every ``.py`` file of the package (relative path + bytes).

    Computed once per process; the package's folders are disjoint, so no file counts twice.
    """
    h = hashlib.sha256()
    for root in _package_dirs():
        for p in sorted(root.rglob("*.py")):
            if "__pycache__" in p.parts:
                continue
            h.update(f"{root.name}/{p.relative_to(root).as_posix()}\0".encode())
            h.update(p.read_bytes())
            h.update(b"\0")
    return h.hexdigest()[:16]


def _repo_root() -> Path:
    return Path(__file__).resolve().parent.parent


def git_commit() -> str | None:
    """Commit of the source tree, read from ``.git`` without running git (so every executor and
    the CLI agree); ``RESBENCH_GIT_COMMIT`` wins (e.g. inside the Docker image); else None."""
    if os.environ.get("RESBENCH_GIT_COMMIT"):
        return os.environ["RESBENCH_GIT_COMMIT"]
    git = _repo_root() / ".git"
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


@functools.lru_cache(maxsize=1)
def git_dirty() -> bool | None:
    """Whether tracked files differ from the commit (``git status``); None without git or a
    checkout (e.g. an installed wheel or the Docker image)."""
    if os.environ.get("RESBENCH_GIT_COMMIT") or not (_repo_root() / ".git").exists():
        return None
    try:
        out = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"],
                             cwd=_repo_root(), capture_output=True, text=True, timeout=20)
    except (OSError, subprocess.SubprocessError):
        return None
    return bool(out.stdout.strip()) if out.returncode == 0 else None


def code_identity() -> dict:
    """The code identity stored in every record (module docstring)."""
    return {"resbench": __version__, "source_hash": source_hash(), "git_commit": git_commit(),
            "git_dirty": git_dirty(), "versions": package_versions()}


def same_code(a: dict, b: dict) -> bool:
    """Whether two code identities describe the same code (source hash and versions)."""
    return a.get("source_hash") == b.get("source_hash") and a.get("versions") == b.get("versions")


def code_difference(old: dict, new: dict) -> str:
    """One phrase saying how ``old`` differs from ``new`` (for stale-record messages)."""
    parts = []
    if old.get("source_hash") != new.get("source_hash"):
        parts.append(f"source {old.get('source_hash')} -> {new.get('source_hash')} "
                     f"(commit {str(old.get('git_commit'))[:10]} -> "
                     f"{str(new.get('git_commit'))[:10]})")
    ov, nv = old.get("versions") or {}, new.get("versions") or {}
    for k in sorted(set(ov) | set(nv)):
        if ov.get(k) != nv.get(k):
            parts.append(f"{k} {ov.get(k)} -> {nv.get(k)}")
    return "; ".join(parts) or "same code"
