"""Tiny fake cell functions for sweep and executor tests: ``(Cell) -> record dict``, fast.

Each is named as ``"fake_cells:NAME"`` (this folder is on ``sys.path`` under pytest, and the
executors forward the driver's ``sys.path`` to their workers). ``by_method`` picks a behaviour
from the cell's method name, so one sweep can mix good and bad cells.

Records are deterministic functions of the cell (``wall_time_s`` and ``created`` aside), so two
executors running the same cells must give the same records.
"""

from __future__ import annotations

import datetime as _dt
import os
import random
import signal
import time

from resbench.records import SCHEMA, Cell


def make_record(cell: Cell, wall_time_s: float = 0.0) -> dict:
    """A valid ok record of ``cell`` whose episode outcomes derive from the cell's seed."""
    rng = random.Random(f"{cell.key}")
    n = min(cell.episodes, 10)
    eps = []
    for i in range(n):
        success = rng.random() < 0.6
        eps.append({"index": i, "seed": 1000 * cell.seed + i, "success": success,
                    "return": round(rng.uniform(-1.0, 1.0), 6),
                    "final_pos_error_mm": round(rng.uniform(0.1, 9.0), 6),
                    "final_ori_error_deg": round(rng.uniform(0.1, 5.0), 6), "length": 50})
    return {
        "schema": SCHEMA,
        "status": "ok",
        "cell": cell.to_dict(),
        "task": {"id": cell.task, "version": 1, "spec": {}, "spec_hash": "0" * 12},
        "method": {"name": cell.method, "config": dict(cell.overrides.get("method", {}))},
        "backend": {"name": cell.backend, "version": "fake"},
        "episodes": eps,
        "success_rate": sum(e["success"] for e in eps) / n,
        "curve": [{"train_episodes": cell.episodes, "success_rate": 0.5, "eval_episodes": n}],
        "versions": {"resbench": "test"},
        "git_commit": None,
        "wall_time_s": wall_time_s,
        "created": _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "error": None,
    }


def ok_cell(cell: Cell) -> dict:
    """Returns a valid record at once."""
    return make_record(cell)


def raising_cell(cell: Cell) -> dict:
    """Raises, as a cell whose env cannot be built would."""
    raise RuntimeError(f"fake failure in {cell.key}")


def nan_cell(cell: Cell) -> dict:
    """Returns a record with a NaN (a diverged run)."""
    rec = make_record(cell)
    rec["episodes"][0]["return"] = float("nan")
    return rec


def sleeping_cell(cell: Cell) -> dict:
    """Sleeps 60 s: only a timeout ends it."""
    time.sleep(60)
    return make_record(cell)


def crashing_cell(cell: Cell) -> dict:
    """Kills its own process with SIGSEGV, as a crash in native code would."""
    os.kill(os.getpid(), signal.SIGSEGV)
    return make_record(cell)


def invalid_cell(cell: Cell) -> dict:
    """Returns a record that breaks the schema (success rate disagrees with the episodes)."""
    rec = make_record(cell)
    rec["success_rate"] = 2.0
    return rec


def cpu_cell(cell: Cell) -> dict:
    """Burns one CPU for ``FAKE_CPU_S`` seconds (default 1.0), then returns a valid record."""
    seconds = float(os.environ.get("FAKE_CPU_S", "1.0"))
    t0 = time.perf_counter()
    x = 0
    while time.perf_counter() - t0 < seconds:
        for i in range(10_000):
            x += i * i
    return make_record(cell, wall_time_s=time.perf_counter() - t0)


def short_cell(cell: Cell) -> dict:
    """Sleeps ``FAKE_SLEEP_S`` seconds (default 0.3), then returns a valid record."""
    time.sleep(float(os.environ.get("FAKE_SLEEP_S", "0.3")))
    return make_record(cell)


def threads_cell(cell: Cell) -> dict:
    """A valid record whose method config reports the worker's thread-pinning variables."""
    rec = make_record(cell)
    rec["method"]["config"]["env"] = {v: os.environ.get(v) for v in
                                      ("OMP_NUM_THREADS", "MKL_NUM_THREADS",
                                       "OPENBLAS_NUM_THREADS")}
    return rec


BEHAVIOURS = {"ok": ok_cell, "raise": raising_cell, "nan": nan_cell, "sleep": sleeping_cell,
              "crash": crashing_cell, "invalid": invalid_cell, "cpu": cpu_cell,
              "short": short_cell}
"""Method name -> fake cell function, for ``by_method``."""


def by_method(cell: Cell) -> dict:
    """Behaves as ``BEHAVIOURS[cell.method]``."""
    return BEHAVIOURS[cell.method](cell)
