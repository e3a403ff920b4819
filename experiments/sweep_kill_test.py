"""Kill test: SIGKILL a sweep at random moments, restart it, and check every cell's record.

A sweep of >= 12 short cells is started as a subprocess (``python -m resbench sweep run``),
killed with SIGKILL after a random delay, and restarted, ``--kills`` times; a last run then
finishes it. At the end every cell must have exactly one valid, current ``ok`` record (of this
spec and code), and no temp files (partial writes) or stale records may remain. Prints what
happened at each kill and the verdict; exits 1 if the check fails.

The default sweep names a real task and method (the CLI resolves every cell with the
registries) but runs the fake cell function ``fake_cells:cpu_cell``, which burns ``--cpu-s``
seconds and builds no engine.

    python experiments/sweep_kill_test.py                   # 12 fake CPU cells of 1 s, 5 kills
    python experiments/sweep_kill_test.py --spec experiments/sweeps/kill_test_promp.toml \
        --cell-fn resbench.runner:run_cell                  # 12 real cells
"""

from __future__ import annotations

import argparse
import collections
import os
import random
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from resbench.cell import Cell, CellError
from resbench.results.records import RECORD_NAME_RE, RecordError, load_record
from resbench.sweeps.plan import plan, resolve_all
from resbench.sweeps.spec import SweepError, SweepSpec
from resbench.tasks.registry import resolve

REPO = Path(__file__).resolve().parent.parent
FAKE_DIR = REPO / "tests" / "benchmark"


def resolve_task(name: str) -> str:
    return resolve(name).id


def default_spec(path: Path, cells: int) -> None:
    """``cells`` cells of a fixed method (one per seed) with a 4-episode evaluation set."""
    path.write_text(f'tasks = ["block-insertion-v1"]\nmethods = ["promp"]\n'
                    f'backends = ["pybullet"]\nseeds = "0-{cells - 1}"\ntrain_episodes = 1\n\n'
                    f'[overrides.protocol]\neval_episodes = 4\ncurve_episodes = 2\n')


def count_records(out: Path) -> int:
    return sum(1 for p in out.rglob("*.json") if not p.name.startswith("."))


def check(out: Path, spec: SweepSpec) -> list[str]:
    """Problems found under ``out``: empty when every cell has exactly one valid, current ok
    record and nothing else is left there."""
    problems = []
    expected = {rc.cell.key for rc in resolve_all(spec, resolve_task=resolve_task)}
    seen: collections.Counter = collections.Counter()
    for p in sorted(out.rglob("*")):
        if not p.is_file() or p.name == ".sweep.lock":
            continue
        if not RECORD_NAME_RE.match(p.name):  # temp files, kept stale records, ...
            problems.append(f"left-over file {p}")
            continue
        try:
            rec = load_record(p)
            cell = Cell.from_dict(rec["cell"])
        except (RecordError, CellError) as e:
            problems.append(f"invalid record: {e}")
            continue
        seen[cell.key] += 1
        if rec["status"] != "ok":
            problems.append(f"{p}: status {rec['status']} ({rec['error']['message']})")
    for key in expected:
        if seen[key] != 1:
            problems.append(f"cell {key} has {seen[key]} records, expected exactly 1")
    for key in set(seen) - expected:
        problems.append(f"record of a cell not in the sweep: {key}")
    for rc, status, detail in plan(spec, out, resolve_task=resolve_task):
        if status != "done" and seen[rc.cell.key] == 1:
            problems.append(f"cell {rc.cell.key}: record is {status} ({detail})")
    return problems


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--spec", type=Path, default=None,
                    help="sweep TOML (default: --cells fake CPU cells)")
    ap.add_argument("--cell-fn", default="fake_cells:cpu_cell", help="cell function")
    ap.add_argument("--cells", type=int, default=12, help="cells of the default sweep (>= 12)")
    ap.add_argument("--cpu-s", type=float, default=1.0, help="seconds each fake cell burns")
    ap.add_argument("--kills", type=int, default=5, help="SIGKILLs before the last run")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--max-delay", type=float, default=None,
                    help="kill after a uniform random delay in [0.3, this] s "
                         "(default: half of the sweep's expected time)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the random kill moments")
    ap.add_argument("--out", type=Path, default=None, help="records dir (default: a temp dir)")
    args = ap.parse_args()
    if args.spec is None and args.cells < 12:
        ap.error("--cells must be at least 12")

    rng = random.Random(args.seed)
    with tempfile.TemporaryDirectory(prefix="resbench-kill-") as tmp:
        out = args.out or Path(tmp) / "records"
        spec_path = args.spec
        if spec_path is None:
            spec_path = Path(tmp) / "sweep.toml"
            default_spec(spec_path, args.cells)
        try:
            spec = SweepSpec.from_toml(spec_path)
            n = len(resolve_all(spec, resolve_task=resolve_task))
        except SweepError as e:
            ap.error(str(e))
        env = dict(os.environ, FAKE_CPU_S=str(args.cpu_s),
                   PYTHONPATH=os.pathsep.join(filter(None, [str(FAKE_DIR),
                                                            os.environ.get("PYTHONPATH")])))
        cmd = [sys.executable, "-m", "resbench", "sweep", "run", str(spec_path),
               "--out", str(out), "--workers", str(args.workers), "--cell-fn", args.cell_fn]
        max_delay = args.max_delay or max(1.0, n * args.cpu_s / args.workers / 2)
        print(f"kill test: {n} cells, {args.workers} workers, {args.kills} SIGKILLs at random "
              f"moments in [0.3, {max_delay:.1f}] s, cell fn {args.cell_fn}")
        t0 = time.monotonic()
        for k in range(1, args.kills + 1):
            before = count_records(out) if out.exists() else 0
            proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL,
                                    stderr=subprocess.DEVNULL)
            delay = rng.uniform(0.3, max_delay)
            try:
                proc.wait(timeout=delay)
                print(f"  run {k}: finished before its kill at {delay:.2f} s")
            except subprocess.TimeoutExpired:
                proc.send_signal(signal.SIGKILL)
                proc.wait()
                time.sleep(0.7)  # orphaned cell processes notice within 0.5 s and exit
                after = count_records(out) if out.exists() else 0
                print(f"  run {k}: SIGKILL at {delay:.2f} s; records {before} -> {after} of {n}")
        final = subprocess.run(cmd, env=env, capture_output=True, text=True)
        wall = time.monotonic() - t0
        summary = [line for line in final.stderr.splitlines() if line.startswith("sweep")]
        print(f"  final run: exit code {final.returncode}; " + " | ".join(summary))
        problems = check(out, spec)
        if final.returncode != 0:
            problems.append(f"the final run exited with {final.returncode}:\n{final.stderr}")
        if problems:
            print("FAIL:\n  " + "\n  ".join(problems))
            return 1
        print(f"PASS: every one of the {n} cells has exactly one valid ok record and no temp "
              f"files remain ({wall:.1f} s in all)")
        return 0


if __name__ == "__main__":
    sys.exit(main())
