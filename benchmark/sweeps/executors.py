"""Executors: run sweep cells, each in its own fresh, killable worker process.

Every cell runs through one function, ``run_isolated``: it starts a fresh Python interpreter
(``python -m resbench.sweeps.executors``) for the cell, waits for it with the per-cell timeout, and
returns a ``CellOutcome``. The executors only decide *where* ``run_isolated`` is called:

- ``LocalExecutor(workers)``: on this machine, at most ``workers`` cells at once (a thread per
  running cell that only waits on its child process, so the GIL is not contended).
- ``RayExecutor(address, num_cpus)``: as Ray remote tasks (one CPU each) on an existing cluster,
  or on a local one started for the sweep.

Since both call the same function and the sweep driver (``resbench.sweeps.run``) turns outcomes into
records the same way, the two executors give identical records for the same cells, up to the
``wall_time_s`` and ``created`` fields.

Why a fresh interpreter (``subprocess``) per cell, and not a ``ProcessPoolExecutor``:

- **Timeouts.** A pool cannot stop one task; here a cell past its timeout is killed (its whole
  process group, so helper processes it started die too) and recorded as failed. Before the
  kill it gets ``SIGUSR1``, which makes ``faulthandler`` print every thread's stack to the
  cell's log, so the failed record says where the cell was stuck.
- **Crashes stay local.** A segfault or an OOM kill ends one child; no pool breaks
  (``BrokenProcessPool`` cannot happen), and the other cells go on.
- **Thread pinning holds.** ``OMP/MKL/OPENBLAS_NUM_THREADS=1`` are in the child's environment
  before its interpreter starts, so BLAS libraries read them whatever imports them first
  (with ``spawn``/``forkserver`` the parent's ``__main__`` is imported or inherited first).
- **No state leaks between cells** (RNGs, engine connections, caches, leaked memory), so a
  cell's record does not depend on which cells ran before it in the same worker -- this is also
  what makes Ray's reused worker processes give the same records as the local executor.
- **Nothing is unpickled.** The child receives its cell as JSON on stdin and writes its result
  as JSON to a file in a private scratch directory.

The child watches its parent: if the parent dies (the sweep was SIGKILLed), the child kills its
process group within about half a second instead of running on as an orphan.

The cost is one interpreter start per cell (~0.1 s plus the imports of the cell function),
negligible next to a real cell (seconds to hours).

Records are written by the driver, never by a worker: on a cluster the workers need not share
the driver's filesystem, and one writer per output directory keeps the resume logic simple.
"""

from __future__ import annotations

import importlib
import importlib.util
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
import traceback
from concurrent.futures import FIRST_COMPLETED, Future, ThreadPoolExecutor, wait
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator, Mapping, Protocol, Sequence

from resbench.cell import ResolvedCell

DEFAULT_CELL_FN = "resbench.results.fingerprint:run_sealed"
"""The cell function a sweep runs unless told otherwise: the runner's ``run_cell`` plus the
record's fingerprint (``resbench.results.fingerprint``)."""

THREAD_ENV = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS",
              "NUMEXPR_NUM_THREADS", "VECLIB_MAXIMUM_THREADS")
"""Environment variables set to ``1`` in every cell's process, before its interpreter starts."""

_CELL_FN_RE = re.compile(r"^[A-Za-z_][\w]*(\.[A-Za-z_]\w*)*:[A-Za-z_]\w*(\.[A-Za-z_]\w*)*$")

_LOG_TAIL_CHARS = 4000
"""How much of a failed cell's stdout/stderr its error record keeps."""

_KILL_GRACE_S = 1.0
"""After SIGUSR1 (stack dump) on timeout, how long a cell has before SIGKILL."""


class ExecutorError(RuntimeError):
    """An executor cannot be used as asked (missing optional dependency, bad cell function)."""


@dataclass(frozen=True)
class CellOutcome:
    """What running one cell produced, before the driver turns it into a record."""

    cell: ResolvedCell
    """The cell that was run."""
    record: dict | None
    """The record the cell function returned (JSON-decoded; may still hold NaN), or ``None``."""
    error: dict | None
    """``{"type", "message", "traceback"}`` when the cell raised, timed out or crashed."""
    wall_time_s: float
    """Seconds from starting the cell's process to its end, as measured by its parent."""
    host: str
    """Host name of the machine that ran the cell (for progress lines, not for records)."""


class Executor(Protocol):
    """Runs cells and yields their outcomes as they finish (in any order)."""

    def run(self, cells: Sequence[ResolvedCell], cell_fn: str, timeout_s: float | None,
            work_dirs: Mapping[str, str] | None = None) -> Iterator[CellOutcome]:
        """Yield one ``CellOutcome`` per cell. Closing the iterator stops the cells still running.
        ``work_dirs`` maps a cell's key to its checkpoint directory (see ``run_isolated``)."""
        ...


def check_cell_fn(cell_fn: str) -> None:
    """Raise ``ExecutorError`` unless ``cell_fn`` is a ``"module:attr"`` whose module exists.

    The module is located, not imported: the cell function is imported only in the workers.
    """
    if not _CELL_FN_RE.match(cell_fn):
        raise ExecutorError(
            f"cell function {cell_fn!r} must be a 'module:attr' string, "
            f"e.g. {DEFAULT_CELL_FN!r}")
    module = cell_fn.split(":")[0]
    try:
        found = importlib.util.find_spec(module) is not None
    except (ImportError, ValueError):
        found = False
    if not found:
        raise ExecutorError(
            f"cannot find module {module!r} of cell function {cell_fn!r}: check the name, "
            f"or that the module is importable (installed, or on PYTHONPATH)")


def _worker_env() -> dict[str, str]:
    env = dict(os.environ)
    for name in THREAD_ENV:
        env[name] = "1"
    env["PYTHONUNBUFFERED"] = "1"
    return env


def _kill_group(proc: subprocess.Popen) -> None:
    """SIGKILL the cell's process group (the child is the leader of its own session)."""
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):
        pass
    try:
        proc.kill()
    except ProcessLookupError:
        pass


class _Running:
    """The cell processes running now, so that an interrupted sweep can kill them all."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._procs: set[subprocess.Popen] = set()
        self._closed = False

    def add(self, proc: subprocess.Popen) -> None:
        """Track ``proc``; after ``kill_all`` a new process is killed at once."""
        with self._lock:
            if self._closed:
                _kill_group(proc)
            else:
                self._procs.add(proc)

    def discard(self, proc: subprocess.Popen) -> None:
        with self._lock:
            self._procs.discard(proc)

    def kill_all(self) -> None:
        with self._lock:
            self._closed = True
            for proc in self._procs:
                _kill_group(proc)


_SCRATCH_PREFIX = "resbench-cell-"
_scratch_checked = False


def _remove_orphaned_scratch() -> None:
    """Once per process: delete scratch dirs of cell parents that are gone (SIGKILLed sweeps).

    A scratch dir is named ``resbench-cell-<parent pid>-*``; the child also removes its own
    when it sees its parent die, but a parent killed right after its child exited leaves one.
    """
    global _scratch_checked
    if _scratch_checked:
        return
    _scratch_checked = True
    for d in Path(tempfile.gettempdir()).glob(f"{_SCRATCH_PREFIX}*-*"):
        try:
            pid = int(d.name[len(_SCRATCH_PREFIX):].split("-")[0])
            os.kill(pid, 0)
        except ValueError:
            continue
        except ProcessLookupError:
            shutil.rmtree(d, ignore_errors=True)
        except PermissionError:  # alive, another user's
            continue


def _tail(path: Path) -> str:
    try:
        with open(path, "rb") as f:
            f.seek(0, os.SEEK_END)
            size = f.tell()
            f.seek(max(0, size - _LOG_TAIL_CHARS))
            return f.read().decode("utf-8", "replace")
    except OSError:
        return ""


def _error(type_: str, message: str, tb: str = "") -> dict:
    return {"type": type_, "message": message, "traceback": tb}


def run_isolated(cell: ResolvedCell, cell_fn: str, timeout_s: float | None,
                 sys_path: Sequence[str] = (), running: _Running | None = None,
                 work_dir: str | None = None) -> CellOutcome:
    """Run ``cell_fn(cell)`` in a fresh interpreter; never raises for the cell's own failures.

    Args:
        cell: the cell to run.
        cell_fn: ``"module:attr"`` of a function ``(ResolvedCell) -> dict`` returning a record.
        timeout_s: seconds before the cell is killed and recorded as timed out; ``None``: never.
        sys_path: entries appended to the child's ``sys.path`` (the driver's), so a cell
            function the driver can import is importable in the child too.
        running: where the child is tracked while it runs, so that an executor can kill every
            running cell when the sweep is interrupted.
        work_dir: if given, the cell function is called ``cell_fn(cell, work_dir=Path(work_dir))``
            (where a learner checkpoints and resumes), else ``cell_fn(cell)``.
    """
    host = os.uname().nodename
    _remove_orphaned_scratch()
    scratch = Path(tempfile.mkdtemp(prefix=f"{_SCRATCH_PREFIX}{os.getpid()}-"))
    log_path, result_path = scratch / "log.txt", scratch / "result.json"
    request = {"cell": cell.to_dict(), "cell_fn": cell_fn, "sys_path": list(sys_path),
               "result": str(result_path), "scratch": str(scratch), "work_dir": work_dir}
    t0 = time.monotonic()
    timed_out = False
    try:
        with open(log_path, "wb") as log:
            proc = subprocess.Popen(
                [sys.executable, "-m", "resbench.sweeps.executors"], stdin=subprocess.PIPE,
                stdout=log, stderr=subprocess.STDOUT, env=_worker_env(),
                start_new_session=True, close_fds=True)
        if running is not None:
            running.add(proc)
        try:
            try:
                proc.stdin.write(json.dumps(request).encode())
                proc.stdin.close()
            except BrokenPipeError:  # the child died at once; its exit code tells why
                pass
            try:
                proc.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                timed_out = True
                try:  # faulthandler in the child dumps all stacks to the log on SIGUSR1
                    os.kill(proc.pid, signal.SIGUSR1)
                    proc.wait(timeout=_KILL_GRACE_S)
                except (ProcessLookupError, subprocess.TimeoutExpired):
                    pass
        finally:
            _kill_group(proc)  # also reaps helper processes the cell left behind
            proc.wait()
            if running is not None:
                running.discard(proc)
        wall = time.monotonic() - t0

        if timed_out:
            return CellOutcome(cell, None, _error(
                "Timeout", f"the cell ran longer than its timeout of {timeout_s:g} s and was "
                f"killed; raise --timeout if it needs more time",
                "stacks at the timeout and the end of the cell's output:\n" + _tail(log_path)),
                wall, host)
        try:
            result = json.loads(result_path.read_text())
        except (OSError, json.JSONDecodeError):
            code = proc.returncode
            how = (f"was killed by signal {-code} ({signal.Signals(-code).name})"
                   if code is not None and code < 0 else f"exited with code {code}")
            return CellOutcome(cell, None, _error(
                "WorkerCrashed", f"the cell's worker process {how} before returning a result "
                f"(a crash in native code, or killed for memory?)",
                "end of the cell's output:\n" + _tail(log_path)), wall, host)
        if result["ok"]:
            return CellOutcome(cell, result["record"], None, wall, host)
        err = result["error"]
        tail = _tail(log_path)
        if tail.strip():
            err = dict(err, traceback=err["traceback"] + "\nend of the cell's output:\n" + tail)
        return CellOutcome(cell, None, err, wall, host)
    finally:
        shutil.rmtree(scratch, ignore_errors=True)


# ----------------------------------------------------------------------------- local


class LocalExecutor:
    """Runs cells on this machine, each in its own process, at most ``workers`` at once."""

    def __init__(self, workers: int | None = None) -> None:
        """``workers``: cells run at once; ``None`` means ``os.cpu_count()``."""
        n = (os.cpu_count() or 1) if workers is None else workers
        if not isinstance(n, int) or n < 1:
            raise ExecutorError(f"workers must be a positive integer, got {workers!r}")
        self.workers: int = n
        """How many cells run at once."""

    def run(self, cells: Sequence[ResolvedCell], cell_fn: str, timeout_s: float | None,
            work_dirs: Mapping[str, str] | None = None) -> Iterator[CellOutcome]:
        """Yield outcomes as cells finish; closing the iterator kills the running cells."""
        check_cell_fn(cell_fn)
        running = _Running()
        sys_path = list(sys.path)

        def one(cell: ResolvedCell) -> CellOutcome:
            return run_isolated(cell, cell_fn, timeout_s, sys_path, running,
                                (work_dirs or {}).get(cell.cell.key))

        pool = ThreadPoolExecutor(max_workers=self.workers, thread_name_prefix="resbench-cell")
        try:
            futures: set[Future] = {pool.submit(one, c) for c in cells}
            while futures:
                done, futures = wait(futures, return_when=FIRST_COMPLETED)
                for f in done:
                    yield f.result()
        finally:
            running.kill_all()
            pool.shutdown(wait=True, cancel_futures=True)


# ----------------------------------------------------------------------------- ray


def _import_ray():
    try:
        import ray
    except ImportError:
        raise ExecutorError(
            "the Ray executor needs Ray, which is not installed: pip install 'resbench[ray]' "
            "(or use the local executor, --executor local)") from None
    return ray


class RayExecutor:
    """Runs cells as Ray remote tasks (one CPU each), each cell still in its own process.

    With ``address`` the executor joins that cluster; without it, it uses the Ray instance this
    process already initialised, or starts a local one (``num_cpus`` CPUs) and shuts it down
    after the sweep. Workers must be able to import ``resbench`` and the cell function; records
    are written by the driver, so workers need not share its filesystem.
    """

    def __init__(self, address: str | None = None, num_cpus: int | None = None) -> None:
        """Raise ``ExecutorError`` saying how to install Ray if it is missing."""
        _import_ray()
        if num_cpus is not None and (not isinstance(num_cpus, int) or num_cpus < 1):
            raise ExecutorError(f"num_cpus must be a positive integer, got {num_cpus!r}")
        if address is not None and num_cpus is not None:
            raise ExecutorError("num_cpus sizes a local Ray instance; it cannot be given with "
                                "an address (the cluster's size is fixed by the cluster)")
        self.address: str | None = address
        """Ray cluster address (``"auto"``, ``"ray://host:10001"``, ...); ``None``: local."""
        self.num_cpus: int | None = num_cpus
        """CPUs of the local Ray instance started for the sweep; ``None``: Ray's default."""

    def run(self, cells: Sequence[ResolvedCell], cell_fn: str, timeout_s: float | None,
            work_dirs: Mapping[str, str] | None = None) -> Iterator[CellOutcome]:
        """Yield outcomes as cells finish; closing the iterator cancels the remaining tasks.
        Checkpoint directories are on the worker's file system (shared storage to resume)."""
        ray = _import_ray()
        check_cell_fn(cell_fn)
        started = False
        if not ray.is_initialized():
            if self.address is not None:
                ray.init(address=self.address)
            else:
                ray.init(num_cpus=self.num_cpus, include_dashboard=False)
            started = True
        remote = ray.remote(num_cpus=1)(run_isolated)
        sys_path = list(sys.path)
        refs = {remote.remote(c, cell_fn, timeout_s, sys_path, None,
                              (work_dirs or {}).get(c.cell.key)): c for c in cells}
        try:
            pending = list(refs)
            while pending:
                ready, pending = ray.wait(pending, num_returns=1)
                for ref in ready:
                    try:
                        yield ray.get(ref)
                    except ray.exceptions.RayError as e:  # the worker or its node died
                        yield CellOutcome(refs[ref], None, _error(
                            "WorkerCrashed", f"the Ray task of this cell failed: "
                            f"{type(e).__name__}: {e}".strip(), traceback.format_exc()),
                            0.0, "")
        finally:
            for ref in refs:
                try:
                    ray.cancel(ref, force=True)
                except Exception:  # already finished, or the cluster is gone
                    pass
            if started:
                ray.shutdown()


# ----------------------------------------------------------------------------- child


def _to_builtin(obj):
    """JSON fallback for numpy scalars and arrays; anything else is an error."""
    if hasattr(obj, "tolist"):
        return obj.tolist()
    if hasattr(obj, "item"):
        return obj.item()
    raise TypeError(f"the record holds a {type(obj).__name__}, which is not JSON-serialisable")


def _watch_parent(ppid: int, scratch: str) -> None:
    """If the parent dies, remove the scratch dir and kill this process group."""
    while True:
        time.sleep(0.5)
        if os.getppid() != ppid:
            shutil.rmtree(scratch, ignore_errors=True)
            os.killpg(os.getpgrp(), signal.SIGKILL)


def _pin_torch_threads() -> None:
    """``torch.set_num_threads(1)`` if the cell function's module imported torch.

    Torch is not imported here just to pin it (that costs ~1-2 s per cell for cells that never
    use it); a cell that imports torch later still gets one intra-op thread, as torch reads
    ``OMP_NUM_THREADS`` (set to 1 in this process's environment) when it starts its pool.
    """
    torch = sys.modules.get("torch")
    if torch is None:
        return
    torch.set_num_threads(1)
    try:
        torch.set_num_interop_threads(1)
    except RuntimeError:  # already set, or inter-op work has started
        pass


def _worker_main() -> None:
    """Entry point of a cell's process: read the request on stdin, write the result file."""
    import faulthandler

    faulthandler.enable()
    faulthandler.register(signal.SIGUSR1, all_threads=True)
    request = json.loads(sys.stdin.read())
    parent = os.getppid()
    threading.Thread(target=_watch_parent, args=(parent, request["scratch"]),
                     daemon=True).start()
    for p in request["sys_path"]:
        if p not in sys.path:
            sys.path.append(p)
    try:
        module, attr = request["cell_fn"].split(":")
        fn = importlib.import_module(module)
        for part in attr.split("."):
            fn = getattr(fn, part)
        _pin_torch_threads()
        rc = ResolvedCell.from_dict(request["cell"])
        work = request.get("work_dir")
        record = fn(rc) if work is None else fn(rc, work_dir=Path(work))
        result = {"ok": True, "record": json.loads(json.dumps(record, default=_to_builtin))}
    except BaseException as e:  # noqa: BLE001  (the cell's failure is its result)
        result = {"ok": False, "error": _error(type(e).__name__, str(e) or repr(e),
                                               traceback.format_exc())}
    out = Path(request["result"])
    tmp = out.with_suffix(".tmp")
    tmp.write_text(json.dumps(result))
    os.replace(tmp, out)
    if os.getppid() != parent:  # nobody will read it
        shutil.rmtree(request["scratch"], ignore_errors=True)


if __name__ == "__main__":
    _worker_main()
