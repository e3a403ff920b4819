"""Sweeps: a grid of cells (task x method x backend x seed), run resumably into result records.

A sweep is a small TOML file (or command-line flags)::

    tasks = ["block-insertion-v1", "lever-pull"]      # ids or aliases (resolved by the caller)
    methods = ["promp", "residual-always"]
    backends = ["pybullet", "sapien"]
    seeds = [0, 1, 2, 3, 4]
    episodes = 20

    [overrides.task]                                  # optional; part of every cell's hash
    position_noise_mm = 5.0
    [overrides.method]
    learning_rate = 3e-4

It expands into ``Cell`` objects in that order (tasks, then methods, backends, seeds). Running a
sweep writes one record per cell at ``record_path(out_dir, cell)``, atomically, from the driver:

- a cell whose record exists, validates and has status ``"ok"`` is skipped, so re-running the
  same command after a crash, SIGKILL or Ctrl-C resumes where it stopped;
- a corrupt or partial record, or a ``"failed"`` one, is reported and its cell rerun;
- a cell that raises, returns a NaN/inf anywhere in its record (it diverged), returns an invalid
  record, crashes its worker, or runs past the per-cell timeout gets a ``"failed"`` record
  (``error = {type, message, traceback}``, no episodes, success rate 0) and the sweep goes on.

One sweep at a time writes to an output directory (a ``flock`` on ``OUT/.sweep.lock``, released
by the kernel even on SIGKILL); a second one is refused with an error, since two drivers would
run the same cells twice. Temp files left by a write killed half-way are removed when the next
sweep starts.

Command line (wired into ``benchmark`` by ``add_sweep_parser``; also ``python -m resbench.sweep``)::

    benchmark sweep plan FILE [--out DIR]
    benchmark sweep run FILE [--out DIR] [--executor local|ray] [--address ADDR]
                             [--workers N] [--timeout S] [--cell-fn MODULE:ATTR]

``run`` exits with 0 when every cell has an ok record, ``N`` (1-100, capped) when ``N`` cells
failed, 101 when the sweep could not start (bad spec, locked output directory, missing Ray) and
130 when interrupted.
"""

from __future__ import annotations

import argparse
import contextlib
import datetime as _dt
import fcntl
import itertools
import json
import math
import os
import sys
import time
import tomllib
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Callable, Iterator, Sequence, TextIO

from resbench.executors import (DEFAULT_CELL_FN, CellOutcome, Executor, ExecutorError,
                                LocalExecutor, RayExecutor, check_cell_fn)
from resbench.records import (SCHEMA, Cell, RecordError, load_record, record_path,
                              validate_record, write_json_atomic)
from resbench.provenance import git_commit, package_versions
from resbench.tasks.atomic import TEMP_PREFIX, TEMP_SUFFIX

STATUSES = ("done", "missing", "corrupt", "failed")
"""States of a cell in a plan: ``done`` (valid ok record) is skipped; the others are run."""

EXIT_CANNOT_START = 101
"""Exit code of ``sweep run``/``plan`` when the sweep could not start."""
EXIT_INTERRUPTED = 130
"""Exit code of ``sweep run`` after Ctrl-C (128 + SIGINT)."""

LOCK_NAME = ".sweep.lock"
"""Lock file in the output directory; one sweep at a time writes there."""


class SweepError(ValueError):
    """A sweep spec is malformed, or a sweep cannot run as asked."""


def identity(task: str) -> str:
    """The default task resolver: take task names as given."""
    return task


# ----------------------------------------------------------------------------- spec


def _str_tuple(name: str, value: object) -> tuple[str, ...]:
    if isinstance(value, str) or not isinstance(value, (list, tuple)) or not value:
        raise SweepError(f"{name} must be a non-empty list of names, e.g. {name} = [\"a\", \"b\"]; "
                         f"got {value!r}")
    for v in value:
        if not isinstance(v, str) or not v:
            raise SweepError(f"{name} lists {v!r}; every entry must be a non-empty string")
    dup = sorted({v for v in value if list(value).count(v) > 1})
    if dup:
        raise SweepError(f"{name} lists {dup} more than once")
    return tuple(value)


@dataclass(frozen=True)
class SweepSpec:
    """A grid of cells: every task x method x backend x seed, with one episode budget."""

    tasks: tuple[str, ...]
    """Task ids or aliases; aliases are resolved by the ``resolve`` hook of ``expand``."""
    methods: tuple[str, ...]
    """Registered method names."""
    backends: tuple[str, ...]
    """Physics engines, e.g. ``("pybullet", "sapien")``."""
    seeds: tuple[int, ...]
    """Root seeds (non-negative integers); one cell per seed."""
    episodes: int
    """Episodes per cell: evaluation episodes, or training episodes for learners."""
    overrides: dict = field(default_factory=dict)
    """``{"task": {...}, "method": {...}}`` config overrides, applied to every cell."""

    def __post_init__(self) -> None:
        for name in ("tasks", "methods", "backends"):
            object.__setattr__(self, name, _str_tuple(name, getattr(self, name)))
        seeds = self.seeds
        if isinstance(seeds, (str, int)) or not isinstance(seeds, (list, tuple)) or not seeds:
            raise SweepError(f"seeds must be a non-empty list of integers, e.g. seeds = [0, 1, 2];"
                             f" got {seeds!r}")
        for s in seeds:
            if isinstance(s, bool) or not isinstance(s, int) or s < 0:
                raise SweepError(f"seeds lists {s!r}; seeds are non-negative integers")
        if len(set(seeds)) != len(seeds):
            raise SweepError(f"seeds lists {sorted({s for s in seeds if seeds.count(s) > 1})} "
                             f"more than once")
        object.__setattr__(self, "seeds", tuple(seeds))
        ep = self.episodes
        if isinstance(ep, bool) or not isinstance(ep, int) or ep < 1:
            raise SweepError(f"episodes must be a positive integer, got {ep!r}")
        ov = self.overrides
        if not isinstance(ov, dict):
            raise SweepError(f"overrides must be a table with 'task' and/or 'method' tables, "
                             f"got {ov!r}")
        extra = set(ov) - {"task", "method"}
        if extra:
            raise SweepError(f"unknown overrides sections {sorted(extra)}; valid: "
                             f"['method', 'task'] ([overrides.task], [overrides.method])")
        for k, v in ov.items():
            if not isinstance(v, dict):
                raise SweepError(f"overrides.{k} must be a table of config keys, got {v!r}")
        try:
            json.dumps(ov, allow_nan=False)
        except (TypeError, ValueError) as e:
            raise SweepError(f"overrides must be JSON-serialisable (no dates, no NaN): {e}") from None

    @classmethod
    def from_dict(cls, d: dict) -> "SweepSpec":
        """Build a spec from a parsed TOML/JSON table; unknown keys are an error."""
        names = [f.name for f in fields(cls)]
        if not isinstance(d, dict):
            raise SweepError(f"a sweep spec is a table with keys {names}, got {type(d).__name__}")
        extra = set(d) - set(names)
        if extra:
            raise SweepError(f"unknown sweep keys {sorted(extra)}; valid keys: {names}")
        missing = [n for n in names if n != "overrides" and n not in d]
        if missing:
            raise SweepError(f"the sweep spec lacks {missing} (needs {names[:-1]}, "
                             f"optionally overrides)")
        return cls(**d)

    @classmethod
    def from_toml(cls, path: Path | str) -> "SweepSpec":
        """Read a sweep TOML file; errors name the file."""
        path = Path(path)
        try:
            d = tomllib.loads(path.read_text())
        except FileNotFoundError:
            raise SweepError(f"{path}: no such sweep file") from None
        except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as e:
            raise SweepError(f"{path}: not a readable TOML file ({e})") from None
        try:
            return cls.from_dict(d)
        except SweepError as e:
            raise SweepError(f"{path}: {e}") from None


def expand(spec: SweepSpec, resolve: Callable[[str], str] = identity) -> list[Cell]:
    """The cells of ``spec`` (tasks, then methods, backends, seeds); ``resolve`` maps aliases.

    Two names resolving to one task give its cells once. An empty overrides section is
    dropped, so ``[overrides.task]`` with no keys hashes like no section at all.
    """
    tasks = list(dict.fromkeys(resolve(t) for t in spec.tasks))
    overrides = {k: v for k, v in spec.overrides.items() if v}
    return [Cell(task=t, method=m, backend=b, seed=s, episodes=spec.episodes,
                 overrides=json.loads(json.dumps(overrides)))
            for t, m, b, s in itertools.product(tasks, spec.methods, spec.backends, spec.seeds)]


# ----------------------------------------------------------------------------- plan


def inspect_cell(out_dir: Path | str, cell: Cell) -> tuple[str, str]:
    """``(status, detail)`` of ``cell``'s record under ``out_dir``; status is one of ``STATUSES``."""
    path = record_path(out_dir, cell)
    if not path.exists():
        return "missing", "no record"
    try:
        rec = load_record(path)
        if Cell.from_dict(rec["cell"]) != cell:
            raise RecordError(f"{path}: holds the record of another cell "
                              f"({Cell.from_dict(rec['cell']).key})")
    except (RecordError, TypeError, KeyError, AttributeError) as e:
        return "corrupt", f"{type(e).__name__}: {e}" if not isinstance(e, RecordError) else str(e)
    if rec["status"] != "ok":
        err = rec["error"]
        return "failed", f"{err.get('type', 'Error')}: {err['message']}"
    return "done", f"success {rec['success_rate']:.2f}"


def plan(spec: SweepSpec, out_dir: Path | str,
         resolve: Callable[[str], str] = identity) -> list[tuple[Cell, str]]:
    """``(cell, status)`` for every cell of ``spec``; status in ``STATUSES``."""
    return [(c, inspect_cell(out_dir, c)[0]) for c in expand(spec, resolve)]


# ----------------------------------------------------------------------------- records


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


def _now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")


def failed_record(cell: Cell, error: dict, wall_time_s: float) -> dict:
    """A valid ``"failed"`` record of ``cell``: no episodes, success rate 0, the error."""
    rec = {
        "schema": SCHEMA,
        "status": "failed",
        "cell": cell.to_dict(),
        "task": {"id": cell.task},
        "method": {"name": cell.method, "config": cell.overrides.get("method", {})},
        "backend": {"name": cell.backend, "version": None},
        "episodes": [],
        "success_rate": 0.0,
        "curve": [],
        "versions": package_versions(),
        "git_commit": git_commit(),
        "wall_time_s": float(wall_time_s),
        "created": _now(),
        "error": {"type": str(error.get("type", "Error")), "message": str(error["message"]),
                  "traceback": str(error.get("traceback", ""))},
    }
    return validate_record(rec)


def finalize(outcome: CellOutcome) -> dict:
    """The record to write for ``outcome``: the cell's own if it is sound, else a failed one."""
    cell = outcome.cell
    if outcome.error is not None:
        return failed_record(cell, outcome.error, outcome.wall_time_s)
    rec = outcome.record
    bad = find_non_finite(rec)
    if bad:
        return failed_record(cell, {
            "type": "NonFiniteResult",
            "message": f"the cell's record holds a non-finite number at {bad}: the run diverged",
            "traceback": ""}, outcome.wall_time_s)
    try:
        validate_record(rec)
        got = Cell.from_dict(rec["cell"])
        if got != cell:
            raise RecordError(f"the record is of cell {got.key}, not of the cell it was run for")
    except (RecordError, TypeError, KeyError, AttributeError) as e:
        return failed_record(cell, {
            "type": "InvalidRecord",
            "message": f"the cell function returned a record that does not follow the schema "
                       f"(fix the cell function): {e}",
            "traceback": ""}, outcome.wall_time_s)
    return rec


# ----------------------------------------------------------------------------- lock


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


def remove_stale_temp_files(out_dir: Path, cells: Sequence[Cell]) -> list[Path]:
    """Delete temp files of ``write_json_atomic`` left for ``cells`` by a killed sweep.

    Only call this while holding ``sweep_lock``: then no write of this directory is in flight.
    """
    removed = []
    for cell in cells:
        p = record_path(out_dir, cell)
        if p.parent.is_dir():
            for tmp in p.parent.glob(f"{TEMP_PREFIX}{p.name}.*{TEMP_SUFFIX}"):
                tmp.unlink(missing_ok=True)
                removed.append(tmp)
    return removed


# ----------------------------------------------------------------------------- progress


def _fmt_s(s: float) -> str:
    s = int(round(s))
    return f"{s // 3600}:{s % 3600 // 60:02d}:{s % 60:02d}"


class Progress:
    """One line per finished cell and an overall bar with an ETA.

    A tqdm bar when ``stream`` is a terminal, plain lines (each with its ETA) otherwise.
    """

    def __init__(self, stream: TextIO | None = None, use_tqdm: bool | None = None) -> None:
        self.stream: TextIO = stream if stream is not None else sys.stderr
        """Where lines go (stderr by default)."""
        self.use_tqdm: bool = self.stream.isatty() if use_tqdm is None else use_tqdm
        """Draw a tqdm bar (default: when ``stream`` is a terminal)."""
        self._bar = None
        self._total = 0
        self._done = 0
        self._t0 = time.monotonic()

    def note(self, msg: str) -> None:
        """Print one line (above the bar, if any)."""
        if self._bar is not None:
            self._bar.write(msg, file=self.stream)
        else:
            print(msg, file=self.stream, flush=True)

    def start(self, total: int) -> None:
        """``total`` cells are about to run."""
        self._total, self._done, self._t0 = total, 0, time.monotonic()
        if self.use_tqdm and total:
            from tqdm import tqdm
            self._bar = tqdm(total=total, file=self.stream, unit="cell", dynamic_ncols=True)

    def cell_done(self, record: dict, outcome: CellOutcome) -> None:
        """One cell finished with ``record``."""
        self._done += 1
        width = len(str(self._total))
        if record["status"] == "ok":
            what = f"ok      success {record['success_rate']:.2f}"
        else:
            err = record["error"]
            what = f"FAILED  {err['type']}: {err['message'].splitlines()[0][:160]}"
        host = f" on {outcome.host}" if outcome.host else ""
        line = (f"[{self._done:>{width}}/{self._total}] {outcome.cell.key}  {what}  "
                f"({outcome.wall_time_s:.1f} s{host})")
        if self._bar is None:
            elapsed = time.monotonic() - self._t0
            eta = elapsed / self._done * (self._total - self._done)
            line += f"  eta {_fmt_s(eta)}"
            self.note(line)
        else:
            self.note(line)
            self._bar.update(1)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None


class _Silent(Progress):
    """Progress that prints nothing (the library default)."""

    def __init__(self) -> None:
        super().__init__(stream=sys.stderr, use_tqdm=False)

    def note(self, msg: str) -> None:
        pass


# ----------------------------------------------------------------------------- run


@dataclass(frozen=True)
class SweepResult:
    """What a sweep did."""

    cells: int
    """Cells in the sweep."""
    skipped: int
    """Cells that already had a valid ok record."""
    ran: int
    """Cells run now (missing, corrupt or failed before)."""
    ok: int
    """Cells run now that succeeded."""
    failed: tuple[Cell, ...]
    """Cells run now whose record is ``"failed"``."""
    rerun_corrupt: int
    """Cells run now because their record was corrupt or partial."""
    rerun_failed: int
    """Cells run now because their record was ``"failed"``."""

    @property
    def n_failed(self) -> int:
        """How many cells failed."""
        return len(self.failed)


def run_sweep(spec: SweepSpec, out_dir: Path | str, executor: Executor,
              cell_fn: str = DEFAULT_CELL_FN, timeout_s: float | None = None,
              resolve: Callable[[str], str] = identity,
              progress: Progress | None = None) -> SweepResult:
    """Run every cell of ``spec`` that lacks a valid ok record under ``out_dir``.

    Records are written atomically by this process as cells finish, so a killed sweep loses
    only the cells that were running. Raises ``SweepError`` if the spec is bad or another sweep
    holds ``out_dir``; a cell's own failure never raises, it becomes a failed record.

    Args:
        spec: the grid of cells.
        out_dir: where records go (``record_path(out_dir, cell)``).
        executor: ``LocalExecutor`` or ``RayExecutor``.
        cell_fn: ``"module:attr"`` of ``(Cell) -> record dict``, imported in the workers.
        timeout_s: per-cell timeout in seconds (``None``: none); a cell past it is killed.
        resolve: maps task aliases to ids (e.g. the task registry's resolver).
        progress: where progress goes; ``None``: nowhere.
    """
    if timeout_s is not None and not timeout_s > 0:
        raise SweepError(f"the per-cell timeout must be a positive number of seconds, "
                         f"got {timeout_s!r}")
    try:
        check_cell_fn(cell_fn)
    except ExecutorError as e:
        raise SweepError(str(e)) from None
    progress = progress if progress is not None else _Silent()
    out = Path(out_dir)
    cells = expand(spec, resolve)
    with sweep_lock(out):
        for tmp in remove_stale_temp_files(out, cells):
            progress.note(f"removed a partial write left by an interrupted sweep: {tmp}")
        todo: list[Cell] = []
        corrupt = failed_before = 0
        for cell in cells:
            status, detail = inspect_cell(out, cell)
            if status == "done":
                continue
            todo.append(cell)
            if status == "corrupt":
                corrupt += 1
                progress.note(f"corrupt record, rerunning {cell.key}: {detail}")
            elif status == "failed":
                failed_before += 1
                progress.note(f"rerunning failed cell {cell.key} ({detail})")
        progress.note(f"sweep: {len(cells)} cells, {len(cells) - len(todo)} done, "
                      f"{len(todo)} to run")
        progress.start(len(todo))
        failed: list[Cell] = []
        try:
            with contextlib.closing(executor.run(todo, cell_fn, timeout_s)) as outcomes:
                for outcome in outcomes:
                    rec = finalize(outcome)
                    write_json_atomic(record_path(out, outcome.cell), rec)
                    if rec["status"] != "ok":
                        failed.append(outcome.cell)
                    progress.cell_done(rec, outcome)
        finally:
            progress.close()
    return SweepResult(cells=len(cells), skipped=len(cells) - len(todo), ran=len(todo),
                       ok=len(todo) - len(failed), failed=tuple(failed),
                       rerun_corrupt=corrupt, rerun_failed=failed_before)


# ----------------------------------------------------------------------------- CLI


def _seeds_arg(text: str) -> list[int]:
    """``"0,1,2"`` or ``"0-4"`` (inclusive) or a mix, ``"0-2,7"``."""
    seeds: list[int] = []
    try:
        for part in text.split(","):
            if "-" in part:
                lo, hi = part.split("-")
                seeds.extend(range(int(lo), int(hi) + 1))
            else:
                seeds.append(int(part))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"seeds are integers separated by commas, with inclusive ranges: '0,1,2' or "
            f"'0-4'; got {text!r}") from None
    return seeds


def _list_arg(text: str) -> list[str]:
    return [t.strip() for t in text.split(",") if t.strip()]


def _override_arg(text: str) -> tuple[list[str], object]:
    """``task.key=value`` or ``method.a.b=value``; value parsed as TOML, else kept as a string."""
    key, sep, value = text.partition("=")
    parts = key.strip().split(".")
    if not sep or len(parts) < 2 or not all(parts):
        raise argparse.ArgumentTypeError(
            f"an override is SECTION.KEY=VALUE with SECTION 'task' or 'method', e.g. "
            f"task.position_noise_mm=5; got {text!r}")
    try:
        parsed = tomllib.loads(f"v = {value}")["v"]
    except tomllib.TOMLDecodeError:
        parsed = value
    return parts, parsed


def spec_from_args(args: argparse.Namespace) -> SweepSpec:
    """The sweep of ``args``: the FILE's spec with any flag replacing its key."""
    d: dict = {}
    if args.file is not None:
        spec = SweepSpec.from_toml(args.file)
        d = {f.name: getattr(spec, f.name) for f in fields(SweepSpec)}
        d["overrides"] = json.loads(json.dumps(d["overrides"]))
    for name in ("tasks", "methods", "backends", "seeds", "episodes"):
        value = getattr(args, name)
        if value is not None:
            d[name] = value
    for parts, value in args.override or ():
        node = d.setdefault("overrides", {})
        for p in parts[:-1]:
            node = node.setdefault(p, {})
            if not isinstance(node, dict):
                raise SweepError(f"override {'.'.join(parts)} goes through a non-table value")
        node[parts[-1]] = value
    if args.file is None:
        missing = [f"--{n}" for n in ("tasks", "methods", "backends", "seeds", "episodes")
                   if n not in d]
        if missing:
            raise SweepError(f"give a sweep FILE, or all of {missing}")
    return SweepSpec.from_dict(d)


def _add_spec_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("file", nargs="?", type=Path, default=None,
                   help="sweep TOML file (keys: tasks, methods, backends, seeds, episodes, "
                        "[overrides.task], [overrides.method]); flags below replace its keys")
    p.add_argument("--out", type=Path, default=Path("results"),
                   help="directory of result records (default: results)")
    p.add_argument("--tasks", type=_list_arg, help="comma-separated task ids or aliases")
    p.add_argument("--methods", type=_list_arg, help="comma-separated method names")
    p.add_argument("--backends", type=_list_arg, help="comma-separated engines")
    p.add_argument("--seeds", type=_seeds_arg, help="seeds: '0,1,2' or '0-4' (inclusive)")
    p.add_argument("--episodes", type=int, help="episodes per cell")
    p.add_argument("--override", type=_override_arg, action="append", metavar="SECTION.KEY=V",
                   help="config override, e.g. task.position_noise_mm=5 (repeatable)")


def add_sweep_parser(subparsers: argparse._SubParsersAction,
                     resolve: Callable[[str], str] = identity) -> argparse.ArgumentParser:
    """Add ``sweep plan`` and ``sweep run``; each sets ``func(args) -> int`` (the exit code).

    ``resolve`` maps task aliases to ids (pass the task registry's resolver).
    """
    sweep = subparsers.add_parser("sweep", help="plan or run a grid of cells, resumably",
                                  description=__doc__.split("\n\n")[0])
    sub = sweep.add_subparsers(dest="sweep_command", required=True, metavar="{plan,run}")

    p = sub.add_parser("plan", help="list the cells and which already have valid records")
    _add_spec_args(p)
    p.set_defaults(func=lambda args: cmd_sweep_plan(args, resolve))

    r = sub.add_parser("run", help="run the cells that lack a valid ok record")
    _add_spec_args(r)
    r.add_argument("--executor", choices=("local", "ray"), default="local",
                   help="local process pool (default) or Ray")
    r.add_argument("--address", default=None,
                   help="Ray cluster address (default: start a local Ray for the sweep)")
    r.add_argument("--workers", type=int, default=None,
                   help="cells at once (local: default os.cpu_count(); ray: CPUs of the local "
                        "Ray started for the sweep)")
    r.add_argument("--timeout", type=float, default=None, metavar="S",
                   help="per-cell timeout in seconds (default: none)")
    r.add_argument("--cell-fn", default=DEFAULT_CELL_FN, metavar="MODULE:ATTR",
                   help=f"function run for each cell (default: {DEFAULT_CELL_FN})")
    r.set_defaults(func=lambda args: cmd_sweep_run(args, resolve))
    return sweep


def cmd_sweep_plan(args: argparse.Namespace, resolve: Callable[[str], str] = identity) -> int:
    """Print every cell with its status and a summary; 0, or 101 if the spec is bad."""
    try:
        spec = spec_from_args(args)
        rows = [(c, *inspect_cell(args.out, c)) for c in expand(spec, resolve)]
    except (SweepError, LookupError) as e:
        print(f"error: {e}", file=sys.stderr)
        return EXIT_CANNOT_START
    for cell, status, detail in rows:
        print(f"{status:8} {cell.key}  {detail}")
    counts = {s: sum(r[1] == s for r in rows) for s in STATUSES}
    print(f"{counts['done']} of {len(rows)} cells have valid records; "
          f"{len(rows) - counts['done']} to run ({counts['missing']} missing, "
          f"{counts['failed']} failed, {counts['corrupt']} corrupt) in {args.out}")
    return 0


def cmd_sweep_run(args: argparse.Namespace, resolve: Callable[[str], str] = identity) -> int:
    """Run the sweep; exit 0 if all ok, else the number of failed cells (capped at 100)."""
    progress = Progress()
    try:
        spec = spec_from_args(args)
        if args.executor == "ray":
            executor: Executor = RayExecutor(address=args.address, num_cpus=args.workers)
        else:
            if args.address is not None:
                raise SweepError("--address is for --executor ray")
            executor = LocalExecutor(args.workers)
        result = run_sweep(spec, args.out, executor, cell_fn=args.cell_fn,
                           timeout_s=args.timeout, resolve=resolve, progress=progress)
    except (SweepError, ExecutorError, LookupError) as e:
        print(f"error: {e}", file=sys.stderr)
        return EXIT_CANNOT_START
    except KeyboardInterrupt:
        print("\ninterrupted: finished cells are saved; run the same command again to resume",
              file=sys.stderr)
        return EXIT_INTERRUPTED
    print(f"sweep done: {result.cells} cells, {result.skipped} already done, {result.ran} run, "
          f"{result.ok} ok, {result.n_failed} failed; records in {args.out}", file=sys.stderr)
    for cell in result.failed:
        print(f"  failed: {cell.key}  ({record_path(args.out, cell)})", file=sys.stderr)
    return min(result.n_failed, 100)


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m resbench.sweep {plan,run} ...`` (the same as ``benchmark sweep ...``)."""
    parser = argparse.ArgumentParser(prog="python -m resbench.sweep")
    sub = parser.add_subparsers(dest="command", required=True)
    add_sweep_parser(sub)
    args = parser.parse_args(["sweep", *(sys.argv[1:] if argv is None else argv)])
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
