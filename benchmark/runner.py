"""Run one cell (task, method, backend, seed) and build its result record.

``run_cell`` is a pure function of the cell (plus the machine): it writes no record itself, so
the CLI, the local process pool and Ray executors all write records the same way
(``resbench.records.write_json_atomic``).
"""

from __future__ import annotations

import datetime as _dt
import time
from pathlib import Path
from typing import Callable

from resbench.baselines.base import MethodResult, RunContext
from resbench.baselines.methods import resolve_method
from resbench.datasets import demos_for
from resbench.provenance import git_commit, package_versions
from resbench.records import SCHEMA, Cell, short_hash, validate_record
from resbench.tasks.config import ConfigError, to_dict
from resbench.tasks.env import TaskEnv, make_task
from resbench.tasks.registry import resolve
from resbench.tasks.sim import ENGINES, UnknownEngineError, engine_version

def check_cell(cell: Cell) -> Cell:
    """Validate names and overrides before any work; returns the cell with the task id resolved.

    Raises ``UnknownTaskError``, ``UnknownMethodError``, ``UnknownEngineError`` or
    ``ConfigError`` with what was wrong and what is accepted.
    """
    spec = resolve(cell.task)
    resolve_method(cell.method)
    if cell.backend not in ENGINES:
        from resbench.tasks.sim import make_engine  # raises with suggestions
        make_engine(cell.backend)
    if cell.backend not in spec.engines:
        raise UnknownEngineError(f"task {spec.id} does not support engine {cell.backend!r}; "
                                 f"it supports {', '.join(spec.engines)}")
    unknown = set(cell.overrides) - {"task", "method"}
    if unknown:
        raise ConfigError(f"unknown override sections {sorted(unknown)}; use 'task' and 'method'")
    if cell.episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {cell.episodes}")
    if spec.id != cell.task:
        cell = Cell(task=spec.id, method=cell.method, backend=cell.backend, seed=cell.seed,
                    episodes=cell.episodes, overrides=cell.overrides)
    return cell


def run_cell(cell: Cell, work_dir: Path | None = None,
             progress: Callable[[int, int, str], None] | None = None,
             keep_policy: bool = False) -> dict:
    """Run ``cell`` and return its record (schema ``resbench.record/1``, status ``ok``).

    ``work_dir`` is where a learning method may checkpoint (and resume from). Errors propagate;
    executors turn them into failed records. With ``keep_policy`` the returned dict carries the
    final policy under the non-JSON key ``"_policy"`` (the CLI uses it for ``--video``).
    """
    cell = check_cell(cell)
    spec = resolve(cell.task)
    mspec = resolve_method(cell.method)
    task_over = cell.overrides.get("task", {})
    method = mspec.build(cell.overrides.get("method", {}))
    _, task = make_task(spec.id, task_over)
    task_cfg = task.config

    ctx = RunContext(
        make_env=lambda: TaskEnv(spec.id, cell.backend, task_over),
        demos=lambda n, seed: demos_for(spec, task_cfg, n, seed),
        seed=cell.seed, episodes=cell.episodes, max_episode_steps=task.max_episode_steps,
        work_dir=work_dir, progress=progress or (lambda done, total, msg: None))
    t0 = time.perf_counter()
    result: MethodResult = method.run(ctx)
    wall = time.perf_counter() - t0

    task_block = {"id": spec.id, "version": spec.version, "spec": spec.to_dict(),
                  "config": to_dict(task_cfg)}
    task_block["spec_hash"] = short_hash({"spec": task_block["spec"],
                                          "config": task_block["config"]})
    episodes = [e.to_record() for e in result.episodes]
    record = {
        "schema": SCHEMA,
        "status": "ok",
        "cell": cell.to_dict(),
        "task": task_block,
        "method": {"name": mspec.name, "learns": mspec.learns, "config": to_dict(method.config)},
        "backend": {"name": cell.backend, "version": engine_version(cell.backend)},
        "episodes": episodes,
        "success_rate": sum(e["success"] for e in episodes) / len(episodes),
        "curve": result.curve,
        "extra": result.extra,
        "versions": package_versions(),
        "git_commit": git_commit(),
        "wall_time_s": wall,
        "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "error": None,
    }
    validate_record(record)
    if keep_policy:
        record["_policy"] = result.policy
    return record
