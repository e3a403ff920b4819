"""Demonstration datasets: generated from a seed by the task's demonstrator, cached on disk.

A dataset is ``<name>.npz`` (array ``demos`` (n, T+1, 7), no pickle) + ``<name>.json`` (metadata:
task, config, n, seed, generator version). The cache key hashes all of these, so a change of the
task config or of the demonstrator never reuses a stale file.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
from resbench.results.hashing import short_hash
from resbench.results.records import write_json_atomic
from resbench.tasks.atomic import atomic_write
from resbench.tasks.config import to_dict
from resbench.tasks.registry import TaskSpec, load_entry_point


def cache_dir() -> Path:
    """``${RESBENCH_CACHE:-~/.cache/resbench}/demos``."""
    base = os.environ.get("RESBENCH_CACHE") or os.path.join(os.path.expanduser("~"), ".cache",
                                                            "resbench")
    return Path(base) / "demos"


def demo_metadata(spec: TaskSpec, task_config, n: int, seed: int) -> dict:
    fn = load_entry_point(spec.demos_entry_point)
    module = __import__(fn.__module__, fromlist=["GENERATOR_VERSION"])
    return {"task": spec.id, "n": n, "seed": seed,
            "demonstrator": spec.demos_entry_point,
            "generator_version": getattr(module, "GENERATOR_VERSION", 0),
            "format": "demos: (n, T+1, 7) tip poses [x y z qw qx qy qz] in the target frame at "
                      "phases k/T, k = 0..T",
            "config": to_dict(task_config)}


def save_demos(stem: Path | str, demos: np.ndarray, meta: dict) -> tuple[Path, Path]:
    """Write ``<stem>.npz`` and ``<stem>.json`` atomically (temp + fsync + rename)."""
    stem = Path(stem)
    npz = stem.with_name(stem.name + ".npz")
    with atomic_write(npz, "wb") as f:
        np.savez(f, demos=np.asarray(demos, dtype=np.float64))
    return npz, write_json_atomic(stem.with_name(stem.name + ".json"), meta)


def load_demos(stem: Path | str) -> tuple[np.ndarray, dict]:
    """Read a dataset written by ``save_demos`` (``allow_pickle=False``)."""
    stem = Path(stem)
    with np.load(stem.with_name(stem.name + ".npz"), allow_pickle=False) as f:
        demos = f["demos"]
    return demos, json.loads(stem.with_name(stem.name + ".json").read_text())


def demos_for(spec: TaskSpec, task_config, n: int, seed: int,
              root: Path | None = None) -> np.ndarray:
    """The task's ``n`` demonstrations of ``seed``: from the cache, or generated and cached."""
    meta = demo_metadata(spec, task_config, n, seed)
    stem = (root or cache_dir()) / f"{spec.id}-n{n}-seed{seed}-{short_hash(meta)}"
    try:
        demos, stored = load_demos(stem)
        if stored == meta and demos.shape[0] == n:
            return demos
    except (OSError, ValueError, KeyError, json.JSONDecodeError):
        pass  # missing or damaged: regenerate below
    demos = load_entry_point(spec.demos_entry_point)(task_config, n, seed)
    save_demos(stem, demos, meta)
    return demos
