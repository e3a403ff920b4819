"""The sweep driver: run every cell that lacks a current record, write records atomically.

- a cell whose record exists, validates, is ``ok`` and was made from the same resolved spec and
  code is skipped, so re-running the same command after a crash, SIGKILL or Ctrl-C resumes;
- a **stale** record (same request, but another resolved spec — a default changed — or other
  code) is renamed beside itself (``<name>.stale-<created>``, never overwritten in place) and
  its cell rerun, and the sweep says so; with ``reuse_stale`` it is kept and counted as done;
- a corrupt or partial record, or a ``failed`` one, is reported and its cell rerun;
- a cell that raises, returns a NaN/inf anywhere in its record (it diverged), returns an invalid
  record, crashes its worker or runs past the per-cell timeout gets a ``failed`` record and the
  sweep goes on.

One sweep at a time writes to an output directory (a ``flock`` on ``OUT/.sweep.lock``, released
by the kernel even on SIGKILL). Temp files left by a write killed half-way are removed when the
next sweep starts.
"""

from __future__ import annotations

import contextlib
import fcntl
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterator, Sequence

from resbench.cell import Cell, CellError, ResolvedCell
from resbench.results.records import (RecordError, failed_record, keep_stale, record_path,
                                      validate_record, write_json_atomic)
from resbench.sweeps.executors import (DEFAULT_CELL_FN, CellOutcome, Executor, ExecutorError,
                                       check_cell_fn)
from resbench.runner import work_dir_for
from resbench.sweeps.plan import Resolver, plan_cells, resolve_all, sweep_resolver
from resbench.sweeps.progress import Progress
from resbench.sweeps.spec import SweepError, SweepSpec
from resbench.core.atomic import TEMP_PREFIX, TEMP_SUFFIX

LOCK_NAME = ".sweep.lock"
"""Lock file in the output directory; one sweep at a time writes there."""


def find_non_finite(obj: object, where: str = "") -> str | None:
    """Path (``episodes[3].return``) of the first NaN or infinite number in ``obj``, else None."""
    if isinstance(obj, float):
        return None if math.isfinite(obj) else (where or "<record>")
    if isinstance(obj, dict):
        for k, v in obj.items():
            found = find_non_finite(v, f"{where}.{k}" if where else str(k))
            if found:
                return found
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            found = find_non_finite(v, f"{where}[{i}]")
            if found:
                return found
    return None


def finalize(outcome: CellOutcome) -> dict:
    """The record to write for ``outcome``: the cell's own if it is sound, else a failed one."""
    rc = outcome.cell
    if outcome.error is not None:
        return failed_record(rc, outcome.error, outcome.wall_time_s)
    rec = outcome.record
    bad = find_non_finite(rec)
    if bad:
        return failed_record(rc, {
            "type": "NonFiniteResult",
            "message": f"the cell's record holds a non-finite number at {bad}: the run diverged",
            "traceback": ""}, outcome.wall_time_s)
    try:
        validate_record(rec)
        got = Cell.from_dict(rec["cell"])
        if got != rc.cell or rec["spec_hash"] != rc.spec_hash:
            raise RecordError(f"the record is of cell {got.key} (spec {rec['spec_hash']}), not "
                              f"of the cell it was run for ({rc.cell.key}, {rc.spec_hash})")
    except (RecordError, CellError, TypeError, KeyError, AttributeError) as e:
        return failed_record(rc, {
            "type": "InvalidRecord",
            "message": f"the cell function returned a record that does not follow the schema "
                       f"(fix the cell function): {e}",
            "traceback": ""}, outcome.wall_time_s)
    return rec


@contextlib.contextmanager
def sweep_lock(out_dir: Path) -> Iterator[None]:
    """Hold ``OUT/.sweep.lock`` (``flock``); raise ``SweepError`` if another sweep holds it."""
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / LOCK_NAME
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 64, 0).decode(errors="replace").strip() or "?"
            raise SweepError(
                f"another sweep (pid {holder}) is writing to {out_dir}; wait for it to end, or "
                f"use another --out directory") from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        yield
    finally:
        os.close(fd)  # releases the lock


def remove_stale_temp_files(out_dir: Path, cells: Sequence[ResolvedCell]) -> list[Path]:
    """Delete temp files of ``write_json_atomic`` left for ``cells`` by a killed sweep.

    Only call this while holding ``sweep_lock``: then no write of this directory is in flight.
    """
    removed = []
    for rc in cells:
        p = record_path(out_dir, rc.cell)
        if p.parent.is_dir():
            for tmp in p.parent.glob(f"{TEMP_PREFIX}{p.name}.*{TEMP_SUFFIX}"):
                tmp.unlink(missing_ok=True)
                removed.append(tmp)
    return removed


class _Silent(Progress):
    """Progress that prints nothing (the library default)."""

    def __init__(self) -> None:
        super().__init__(use_tqdm=False)

    def note(self, msg: str) -> None:
        pass


@dataclass(frozen=True)
class SweepResult:
    """What a sweep did."""

    cells: int
    """Cells in the sweep."""
    skipped: int
    """Cells that already had a current ok record (or a stale one kept by ``reuse_stale``)."""
    ran: int
    """Cells run now (missing, stale, corrupt or failed before)."""
    ok: int
    """Cells run now that succeeded."""
    failed: tuple[Cell, ...]
    """Cells run now whose record is ``"failed"``."""
    rerun_corrupt: int
    """Cells run now because their record was corrupt or partial."""
    rerun_failed: int
    """Cells run now because their record was ``"failed"``."""
    rerun_stale: int
    """Cells run now because their record was stale (kept beside, renamed)."""

    @property
    def n_failed(self) -> int:
        """How many cells failed."""
        return len(self.failed)


def _check_run(cell_fn: str, timeout_s: float | None) -> None:
    if timeout_s is not None and not timeout_s > 0:
        raise SweepError(f"--timeout must be a positive number of seconds, got {timeout_s!r}")
    try:
        check_cell_fn(cell_fn)
    except ExecutorError as e:
        raise SweepError(str(e)) from None


def run_sweep(spec: SweepSpec, out_dir: Path | str, executor: Executor,
              cell_fn: str = DEFAULT_CELL_FN, timeout_s: float | None = None,
              resolver: Resolver = sweep_resolver,
              resolve_task: Callable[[str], str] = lambda t: t,
              progress: Progress | None = None, reuse_stale: bool = False,
              checkpoints: bool = False) -> SweepResult:
    """Run every cell of ``spec`` that lacks a current ok record under ``out_dir``.

    Raises ``SweepError`` if the spec or a cell is bad or another sweep holds ``out_dir``; a
    cell's own failure never raises, it becomes a failed record.

    Args:
        spec: the grid of cells.
        out_dir: where records go (``record_path(out_dir, cell)``).
        executor: ``LocalExecutor`` or ``RayExecutor``.
        cell_fn: ``"module:attr"`` of ``(ResolvedCell) -> record dict``, imported in workers.
        timeout_s: per-cell timeout in seconds (``None``: none); a cell past it is killed.
        resolver: resolves each cell once (default: the registries', ``sweep_resolver``).
        resolve_task: maps task aliases to ids before cells are built.
        progress: where progress goes; ``None``: nowhere.
        reuse_stale: keep stale records (counted as done) instead of rerunning their cells.
        checkpoints: give each cell a checkpoint directory ``runner.work_dir_for(out_dir, cell)``
            (the cell function is then called ``cell_fn(cell, work_dir=DIR)``): learners save
            their policy there (for ``benchmark eval``/``submit``) and resume a killed cell.
    """
    _check_run(cell_fn, timeout_s)
    cells = resolve_all(spec, resolver, resolve_task)       # bad input fails before the lock
    return run_cells(cells, out_dir, executor, cell_fn=cell_fn, timeout_s=timeout_s,
                     progress=progress, reuse_stale=reuse_stale, checkpoints=checkpoints)


def run_cells(cells: Sequence[ResolvedCell], out_dir: Path | str, executor: Executor,
              cell_fn: str = DEFAULT_CELL_FN, timeout_s: float | None = None,
              progress: Progress | None = None, reuse_stale: bool = False,
              checkpoints: bool = False) -> SweepResult:
    """``run_sweep`` on cells already resolved, run in the order given: the cells of several
    sweeps (a study's arms, each with its own overrides) share one pool this way. Two cells with
    the same key are a ``SweepError`` (they would write one record); the other arguments are
    ``run_sweep``'s."""
    _check_run(cell_fn, timeout_s)
    seen: set[str] = set()
    for rc in cells:
        if rc.cell.key in seen:
            raise SweepError(f"cell {rc.cell.key} is asked for twice; each cell runs once")
        seen.add(rc.cell.key)
    progress = progress if progress is not None else _Silent()
    out = Path(out_dir)
    with sweep_lock(out):
        planned = plan_cells(cells, out)                    # statuses are read under the lock
        for tmp in remove_stale_temp_files(out, [p.cell for p in planned]):
            progress.note(f"removed a partial write left by an interrupted sweep: {tmp}")
        todo: list[ResolvedCell] = []
        corrupt = failed_before = stale = 0
        for rc, status, detail in planned:
            if status == "done" or (status == "stale" and reuse_stale):
                if status == "stale":
                    progress.note(f"stale record reused (--reuse-stale) for {rc.cell.key}: "
                                  f"{detail}")
                continue
            todo.append(rc)
            if status == "corrupt":
                corrupt += 1
                progress.note(f"corrupt record, rerunning {rc.cell.key}: {detail}")
            elif status == "failed":
                failed_before += 1
                progress.note(f"rerunning failed cell {rc.cell.key} ({detail})")
            elif status == "stale":
                stale += 1
                kept = keep_stale(record_path(out, rc.cell))
                progress.note(f"stale record of {rc.cell.key} ({detail}); kept as {kept.name}, "
                              f"rerunning")
        progress.note(f"sweep: {len(planned)} cells, {len(planned) - len(todo)} done, "
                      f"{len(todo)} to run")
        progress.start(len(todo))
        failed: list[Cell] = []
        try:
            work_dirs = {rc.cell.key: str(work_dir_for(out, rc)) for rc in todo} \
                if checkpoints else None
            with contextlib.closing(executor.run(todo, cell_fn, timeout_s, work_dirs)) \
                    as outcomes:
                for outcome in outcomes:
                    rec = finalize(outcome)
                    write_json_atomic(record_path(out, outcome.cell.cell), rec)
                    if rec["status"] != "ok":
                        failed.append(outcome.cell.cell)
                    progress.cell_done(rec, outcome)
        finally:
            progress.close()
    return SweepResult(cells=len(planned), skipped=len(planned) - len(todo), ran=len(todo),
                       ok=len(todo) - len(failed), failed=tuple(failed),
                       rerun_corrupt=corrupt, rerun_failed=failed_before, rerun_stale=stale)
