"""``benchmark sweep plan|run``: the sweep's command line (flags as in ``benchmark run``).

::

    benchmark sweep plan FILE... [--out DIR] [flags replacing the files' keys]
    benchmark sweep run  FILE... [--out DIR] [--executor local|ray] [--address ADDR]
                                 [--workers N] [--timeout S] [--cell-fn MODULE:ATTR] [--reuse-stale]

Flags that replace a file's keys: ``--tasks``, ``--methods``, ``--backends`` (comma-separated),
``--seeds`` (``0 1 2`` or ``0-4``), ``--train-episodes N``, ``--set SECTION.FIELD=VALUE``.
Several files are several sweeps (e.g. one learner setting each) run in **one pool** into one
``--out``, seed by seed (within a seed, in the files' order), so no worker waits for a sweep's
last cell while another sweep has cells left; the flags replace the keys of every file. A cell
that several files name runs once (it is one record).
``run`` exits 0 when every cell has an ok record, 1 when some cells failed (their records say
why), 2 on bad input (a bad spec, an unknown name, a locked output directory, missing Ray) and
130 when interrupted.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import fields
from pathlib import Path
from typing import Callable

from resbench.args import (DEFAULT_OUT, UsageError, parse_seeds, parse_set, positive_float,
                           positive_int, say)
from resbench.results.records import STATUSES, record_path
from resbench.sweeps.executors import DEFAULT_CELL_FN, Executor, ExecutorError, LocalExecutor
from resbench.sweeps.plan import plan, plan_cells, resolve_sweeps
from resbench.sweeps.progress import Progress
from resbench.sweeps.run import run_cells, run_sweep
from resbench.sweeps.spec import SweepError, SweepSpec

EXIT_FAILED_CELLS = 1


def _list_arg(text: str) -> list[str]:
    items = [t.strip() for t in text.split(",") if t.strip()]
    if not items:
        raise argparse.ArgumentTypeError(f"expected comma-separated names, got {text!r}")
    return items


def _merge(base: dict, extra: dict) -> dict:
    out = json.loads(json.dumps(base))
    for section, values in extra.items():
        node = out.setdefault(section, {})

        def put(d: dict, src: dict) -> None:
            for k, v in src.items():
                if isinstance(v, dict) and isinstance(d.get(k), dict):
                    put(d[k], v)
                else:
                    d[k] = v
        put(node, values)
    return out


def specs_from_args(args: argparse.Namespace) -> list[SweepSpec]:
    """The sweeps of ``args``: each FILE's spec with any flag replacing its key (one spec from
    the flags alone when no FILE is given)."""
    return [_spec(args, file) for file in (args.file or [None])]


def spec_from_args(args: argparse.Namespace) -> SweepSpec:
    """The one sweep of ``args`` (``specs_from_args`` with at most one FILE)."""
    specs = specs_from_args(args)
    if len(specs) != 1:
        raise SweepError(f"expected one sweep FILE, got {len(specs)}")
    return specs[0]


def _spec(args: argparse.Namespace, file: Path | None) -> SweepSpec:
    d: dict = {}
    if file is not None:
        spec = SweepSpec.from_toml(file)
        d = {f.name: getattr(spec, f.name) for f in fields(SweepSpec)}
    for name in ("tasks", "methods", "backends", "train_episodes"):
        value = getattr(args, name)
        if value is not None:
            d[name] = value
    if args.seeds is not None:
        d["seeds"] = parse_seeds(args.seeds)
    if args.set:
        d["overrides"] = _merge(d.get("overrides", {}), parse_set(args.set))
    if file is None:
        missing = [f"--{n.replace('_', '-')}" for n in
                   ("tasks", "methods", "backends", "seeds", "train_episodes") if n not in d]
        if missing:
            raise SweepError(f"give a sweep FILE, or all of {', '.join(missing)}")
    return SweepSpec.from_dict(d)


def _add_spec_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("file", nargs="*", type=Path, default=[],
                   help="sweep TOML file(s) (keys: tasks, methods, backends, seeds, "
                        "train_episodes, [overrides.task|method|protocol]); flags below replace "
                        "their keys; several files run in one pool, seed by seed")
    p.add_argument("--out", type=Path, default=Path(DEFAULT_OUT),
                   help=f"directory of result records (default: {DEFAULT_OUT})")
    p.add_argument("--tasks", type=_list_arg, help="comma-separated task ids or aliases")
    p.add_argument("--methods", type=_list_arg, help="comma-separated method names")
    p.add_argument("--backends", type=_list_arg, help="comma-separated engines")
    p.add_argument("--seeds", nargs="+", metavar="SEED",
                   help="seeds: 0 1 2, or an inclusive range 0-4")
    p.add_argument("--train-episodes", type=positive_int, metavar="N",
                   help="learners' training budget (fixed methods get 0)")
    p.add_argument("--set", action="append", metavar="SECTION.FIELD=VALUE",
                   help="override, e.g. task.clearance=0.003 (repeatable; SECTION is task, "
                        "method or protocol)")


def add_sweep_parser(subparsers, resolve_task: Callable[[str], str]) -> argparse.ArgumentParser:
    """Add ``sweep plan`` and ``sweep run``; each sets ``func(args) -> int`` (the exit code)."""
    sweep = subparsers.add_parser("sweep", help="plan or run a grid of cells, resumably",
                                  description="Plan or run a grid of cells (task x method x "
                                              "backend x seed) resumably.")
    sub = sweep.add_subparsers(dest="sweep_command", required=True, metavar="{plan,run}")

    p = sub.add_parser("plan", help="list the cells and which already have current records")
    _add_spec_args(p)
    p.set_defaults(func=lambda args: cmd_sweep_plan(args, resolve_task))

    r = sub.add_parser("run", help="run the cells that lack a current ok record")
    _add_spec_args(r)
    r.add_argument("--executor", choices=("local", "ray"), default="local",
                   help="local process pool (default) or Ray")
    r.add_argument("--address", default=None,
                   help="Ray cluster address (default: start a local Ray for the sweep)")
    r.add_argument("--workers", type=positive_int, default=None,
                   help="cells at once (local: default os.cpu_count(); ray: CPUs of the local "
                        "Ray started for the sweep)")
    r.add_argument("--timeout", type=positive_float, default=None, metavar="S",
                   help="per-cell timeout in seconds (default: none)")
    r.add_argument("--cell-fn", default=DEFAULT_CELL_FN, metavar="MODULE:ATTR",
                   help=f"function run for each cell, fn(cell, work_dir=DIR), or fn(cell) with "
                        f"--no-checkpoints (default: {DEFAULT_CELL_FN})")
    r.add_argument("--reuse-stale", action="store_true",
                   help="keep records made from another resolved spec or other code instead "
                        "of rerunning them")
    r.add_argument("--no-checkpoints", action="store_true",
                   help="do not keep learners' checkpoints under OUT/.work (then a killed cell "
                        "restarts from scratch and no policy is saved for benchmark eval)")
    r.set_defaults(func=lambda args: cmd_sweep_run(args, resolve_task))
    return sweep


def cmd_sweep_plan(args: argparse.Namespace, resolve_task: Callable[[str], str]) -> int:
    """Print every cell with its status and a summary."""
    specs = specs_from_args(args)
    rows = (plan(specs[0], args.out, resolve_task=resolve_task) if len(specs) == 1 else
            plan_cells(resolve_sweeps(specs, resolve_task=resolve_task), args.out))
    for rc, status, detail in rows:
        print(f"{status:8} {rc.cell.key}  {detail}")
    counts = {s: sum(r.status == s for r in rows) for s in STATUSES}
    print(f"{counts['done']} of {len(rows)} cells have current records; "
          f"{len(rows) - counts['done']} to run ({counts['missing']} missing, "
          f"{counts['stale']} stale, {counts['failed']} failed, {counts['corrupt']} corrupt) "
          f"in {args.out}")
    return 0


def cmd_sweep_run(args: argparse.Namespace, resolve_task: Callable[[str], str]) -> int:
    """Run the sweep(s): 0 if all cells are ok, 1 if some failed."""
    specs = specs_from_args(args)
    cells = (resolve_sweeps(specs, resolve_task=resolve_task) if len(specs) > 1
             else None)                                 # bad input fails before the pool
    try:
        if args.executor == "ray":
            from resbench.sweeps.executors import RayExecutor
            executor: Executor = RayExecutor(address=args.address, num_cpus=args.workers)
        else:
            if args.address is not None:
                raise UsageError("--address is for --executor ray")
            executor = LocalExecutor(args.workers)
    except ExecutorError as e:
        raise UsageError(str(e)) from None
    kw = {"cell_fn": args.cell_fn, "timeout_s": args.timeout, "progress": Progress(),
          "reuse_stale": args.reuse_stale, "checkpoints": not args.no_checkpoints}
    if cells is None:
        result = run_sweep(specs[0], args.out, executor, resolve_task=resolve_task, **kw)
    else:
        result = run_cells(cells, args.out, executor, **kw)
    say(f"sweep done: {result.cells} cells, {result.skipped} already done, {result.ran} run "
        f"({result.rerun_stale} stale), {result.ok} ok, {result.n_failed} failed; records in "
        f"{args.out}")
    for cell in result.failed:
        say(f"  failed: {cell.key}  ({record_path(args.out, cell)})")
    return EXIT_FAILED_CELLS if result.failed else 0
