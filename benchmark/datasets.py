"""Demonstration datasets: generated from a seed by the task's demonstrator, cached on disk.

ProMP demonstrations (``TaskSpec.demos_entry_point``, block insertion): a dataset is
``<name>.npz`` (array ``demos`` (n, T+1, 7), no pickle) + ``<name>.json`` (metadata: task,
config, n, seed, generator version). The cache key hashes all of these, so a change of the task
config or of the demonstrator never reuses a stale file.

Teacher datasets (``TaskSpec.teacher_entry_point``, the dexterous tasks): HDF5 rollouts of the
task's scripted teacher (``resbench.tasks.demos.collect``) on one engine, reset from the
protocol's *training* seed stream of the root seed (``teacher_seeds``), so no demonstration
ever starts from an evaluation episode's state. ``teacher_dataset_for`` caches them under
``${RESBENCH_CACHE:-~/.cache/resbench}/teacher-datasets/`` by the hash of the dataset's
``env_info`` and ``collector`` (task spec and config, engine and its version, teacher and its
version, noise, seeds): another config, engine or teacher is another file, never a stale reuse.
"""

from __future__ import annotations

import contextlib
import json
import os
from pathlib import Path
from typing import Callable

import numpy as np
from resbench.results.hashing import short_hash
from resbench.results.records import write_json_atomic
from resbench.core.atomic import atomic_write
from resbench.core.config import to_dict
from resbench.core.entry_points import load_entry_point
from resbench.tasks.registry import TaskSpec


def _cache_root() -> Path:
    """``${RESBENCH_CACHE:-~/.cache/resbench}``."""
    return Path(os.environ.get("RESBENCH_CACHE") or os.path.join(os.path.expanduser("~"),
                                                                 ".cache", "resbench"))


def cache_dir() -> Path:
    """``${RESBENCH_CACHE:-~/.cache/resbench}/demos``."""
    return _cache_root() / "demos"


def teacher_cache_dir() -> Path:
    """``${RESBENCH_CACHE:-~/.cache/resbench}/teacher-datasets``."""
    return _cache_root() / "teacher-datasets"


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


# ----------------------------------------------------------------------------- teacher datasets
def teacher_seeds(root_seed: int, n: int) -> tuple[list[int], str]:
    """The reset seeds of ``n`` teacher demonstrations for ``root_seed`` — the protocol's
    training stream, ``Protocol.train_seeds(root_seed, n)``, disjoint from every evaluation
    seed by construction — and how they were derived (stored in the dataset's collector)."""
    from resbench.protocol import TRAIN, Protocol
    return (Protocol.train_seeds(root_seed, n),
            f"resbench.protocol.Protocol.train_seeds(root_seed={root_seed}, n={n}) "
            f"(training stream {TRAIN})")


@contextlib.contextmanager
def _exclusive(lock: Path):
    """An exclusive ``flock`` on ``lock`` for the block: one collector per cache entry, so two
    cells of a sweep that need the same dataset collect it once (the second waits, then
    finds it finished)."""
    import fcntl
    lock.parent.mkdir(parents=True, exist_ok=True)
    with open(lock, "a") as f:
        fcntl.flock(f.fileno(), fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(f.fileno(), fcntl.LOCK_UN)


def teacher_dataset_key(spec: TaskSpec, task_config, backend: str, n: int, noise: float,
                        root_seed: int) -> str:
    """``<task id>-<backend>-n<n>-<hash>``: the cache name of a teacher dataset, ``hash`` the
    ``short_hash`` of its ``{"env_info", "collector"}`` (module docstring)."""
    from resbench.tasks.demos.collect import dataset_info
    seeds, source = teacher_seeds(root_seed, n)
    env_info, collector = dataset_info(spec.id, backend, n, noise, seeds, to_dict(task_config),
                                       seed_source=source)
    digest = short_hash({"env_info": env_info, "collector": collector})
    return f"{spec.id}-{backend}-n{n}-{digest}"


def teacher_dataset_for(spec: TaskSpec, task_config, backend: str, n: int, noise: float,
                        root_seed: int, root: Path | None = None,
                        progress: Callable[[int, int, str], None] | None = None) -> Path:
    """The HDF5 dataset of ``n`` teacher episodes of task ``spec`` with ``task_config`` on
    ``backend`` at action-noise std ``noise``, reset from ``teacher_seeds(root_seed, n)``:
    from the cache (``root``, default ``teacher_cache_dir()``), or collected into it first
    (resuming an interrupted collection). ``CollectionError`` for a task without a teacher."""
    from resbench.tasks.demos.collect import collect_dataset
    key = teacher_dataset_key(spec, task_config, backend, n, noise, root_seed)
    path = (root or teacher_cache_dir()) / f"{key}.h5"
    seeds, source = teacher_seeds(root_seed, n)
    with _exclusive(path.with_suffix(".lock")):
        return collect_dataset(spec.id, backend, path, n, noise, seeds, to_dict(task_config),
                               progress=progress, seed_source=source)
