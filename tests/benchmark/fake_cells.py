"""Tiny fake cell functions for sweep and executor tests: ``(ResolvedCell) -> record``, fast.

Each is named as ``"fake_cells:NAME"`` (this folder is on ``sys.path`` under pytest, and the
executors forward the driver's ``sys.path`` to their workers). ``by_method`` picks a behaviour
from the cell's method name, so one sweep can mix good and bad cells; such a sweep names fake
methods, so it must be resolved with ``fake_resolver`` (the registries know none of them).

The cell functions work on any resolved cell, fake or real (``sweep_resolver``): a record's
episodes are the protocol's evaluation set of the cell's seed, as ``validate_record`` demands.
Records are deterministic functions of the resolved cell (``wall_time_s`` and ``created``
aside), so two executors running the same cells must give the same records.
"""

from __future__ import annotations

import os
import random
import signal
import time

from resbench.cell import Cell, ResolvedCell
from resbench.protocol import Protocol
from resbench.provenance import code_identity
from resbench.results.records import SCHEMA, now_utc

FAKE_PROTOCOL = {"eval_episodes": 4, "curve_every": 2, "curve_episodes": 2}
"""The protocol of ``fake_resolver``'s cells (unless overridden): 4 evaluation episodes, so
fake records stay small."""


def fake_resolver(cell: Cell, task_config: dict | None = None) -> ResolvedCell:
    """Resolve a cell of made-up task and method names without the registries.

    The task config is ``task_config`` (default ``{}``) updated with the cell's task overrides,
    the method config is its method overrides, the protocol ``FAKE_PROTOCOL`` updated with its
    protocol overrides. Every fake method "learns", so the cell keeps its budget. Bind
    ``task_config`` (``functools.partial``) to make a resolver whose defaults differ, as after
    a change of a task's default: the same cell then resolves to another ``spec_hash``.
    """
    protocol = Protocol(**{**FAKE_PROTOCOL, **cell.overrides.get("protocol", {})})
    return ResolvedCell(
        cell=cell,
        task={"id": cell.task, "version": 1, "spec": {"id": cell.task, "engines": ["pybullet"]},
              "config": {**(task_config or {}), **cell.overrides.get("task", {})}},
        method={"name": cell.method, "entry_point": "fake_cells:by_method", "learns": True,
                "config": dict(cell.overrides.get("method", {}))},
        protocol=protocol.to_dict())


def make_record(rc: ResolvedCell, wall_time_s: float = 0.0) -> dict:
    """A valid ok record of ``rc`` whose outcomes derive from the resolved cell only.

    Its episodes are the protocol's evaluation set of the cell's seed; a learner's curve has a
    point at each of ``protocol.curve_budgets`` (on the curve subset) and ends with the score,
    the whole set at the budget, as ``resbench.runner.score_policy`` builds it.
    """
    rng = random.Random(f"{rc.cell.key}/{rc.spec_hash}")
    protocol = rc.protocol_obj
    eps = []
    for i, seed in enumerate(protocol.eval_seeds(rc.cell.seed)):
        eps.append({"index": i, "seed": seed, "success": rng.random() < 0.6,
                    "return": round(rng.uniform(-1.0, 1.0), 6), "length": 50,
                    "metrics": {"pos_error_mm": round(rng.uniform(0.1, 9.0), 6)}})
    rate = sum(e["success"] for e in eps) / len(eps)
    n_curve = protocol.curve_episodes
    curve = [{"train_episodes": b, "eval_episodes": n_curve,
              "success_rate": sum(rng.random() < 0.5 for _ in range(n_curve)) / n_curve}
             for b in protocol.curve_budgets(rc.cell.train_episodes)]
    curve.append({"train_episodes": rc.cell.train_episodes, "success_rate": rate,
                  "eval_episodes": len(eps)})
    return {
        "schema": SCHEMA, "status": "ok", **rc.to_dict(), "code": code_identity(),
        "engine": {"name": rc.cell.backend, "version": "fake"},
        "episodes": eps, "success_rate": rate, "curve": curve, "extra": {},
        "wall_time_s": wall_time_s, "created": now_utc(), "error": None,
    }


def ok_cell(rc: ResolvedCell, work_dir=None) -> dict:
    """Returns a valid record at once."""
    return make_record(rc)


def raising_cell(rc: ResolvedCell, work_dir=None) -> dict:
    """Raises, as a cell whose env cannot be built would."""
    raise RuntimeError(f"fake failure in {rc.cell.key}")


def nan_cell(rc: ResolvedCell, work_dir=None) -> dict:
    """Returns a record with a NaN (a diverged run)."""
    rec = make_record(rc)
    rec["episodes"][0]["return"] = float("nan")
    return rec


def sleeping_cell(rc: ResolvedCell, work_dir=None) -> dict:
    """Sleeps 60 s: only a timeout ends it."""
    time.sleep(60)
    return make_record(rc)


def crashing_cell(rc: ResolvedCell, work_dir=None) -> dict:
    """Kills its own process with SIGSEGV, as a crash in native code would."""
    os.kill(os.getpid(), signal.SIGSEGV)
    return make_record(rc)


def invalid_cell(rc: ResolvedCell, work_dir=None) -> dict:
    """Returns a record that breaks the schema (success rate disagrees with the episodes)."""
    rec = make_record(rc)
    rec["success_rate"] = 2.0
    return rec


def wrong_spec_cell(rc: ResolvedCell, work_dir=None) -> dict:
    """Returns a valid record of another resolved spec than the one it was given (as a cell
    function that re-resolves its cell with other defaults would)."""
    other = ResolvedCell(cell=rc.cell, task={**rc.task, "config": {**rc.task["config"],
                                                                  "changed": True}},
                         method=rc.method, protocol=rc.protocol)
    return make_record(other)


def cpu_cell(rc: ResolvedCell, work_dir=None) -> dict:
    """Burns one CPU for ``FAKE_CPU_S`` seconds (default 1.0), then returns a valid record."""
    seconds = float(os.environ.get("FAKE_CPU_S", "1.0"))
    t0 = time.perf_counter()
    x = 0
    while time.perf_counter() - t0 < seconds:
        for i in range(10_000):
            x += i * i
    return make_record(rc, wall_time_s=time.perf_counter() - t0)


def short_cell(rc: ResolvedCell, work_dir=None) -> dict:
    """Sleeps ``FAKE_SLEEP_S`` seconds (default 0.3), then returns a valid record."""
    time.sleep(float(os.environ.get("FAKE_SLEEP_S", "0.3")))
    return make_record(rc)


def threads_cell(rc: ResolvedCell, work_dir=None) -> dict:
    """A valid record whose ``extra`` reports the worker's thread-pinning variables."""
    rec = make_record(rc)
    rec["extra"]["env"] = {v: os.environ.get(v) for v in
                           ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")}
    return rec


def scored_cell(rc: ResolvedCell, work_dir=None) -> dict:
    """A valid record with a residual-PPO-like study score in ``extra``: the method override
    ``level`` (default 0.5) plus a seed-dependent jitter, and ``env_steps``."""
    rec = make_record(rc)
    level = float(rc.method["config"].get("level", 0.5))
    rec["extra"]["score_last_checkpoints"] = min(1.0, level + 0.01 * rc.cell.seed)
    rec["extra"]["env_steps"] = 10 * rc.cell.train_episodes
    steps = rec["extra"]["env_steps"]
    rec["extra"]["train_curve"] = [         # training success per half run: level, then + seed/10
        {"env_steps": steps // 2, "episodes": 2, "success_rate": level, "mean_return": 0.0},
        {"env_steps": steps, "episodes": 2, "success_rate": level + 0.1 * rc.cell.seed,
         "mean_return": 0.0}]
    return rec


BEHAVIOURS = {"ok": ok_cell, "raise": raising_cell, "nan": nan_cell, "sleep": sleeping_cell,
              "crash": crashing_cell, "invalid": invalid_cell, "wrong-spec": wrong_spec_cell,
              "cpu": cpu_cell, "short": short_cell}
"""Method name -> fake cell function, for ``by_method``."""


def by_method(rc: ResolvedCell, work_dir=None) -> dict:
    """Behaves as ``BEHAVIOURS[rc.cell.method]``."""
    return BEHAVIOURS[rc.cell.method](rc)
