"""Sweep scaling: the same sweep of CPU-bound cells with 1 worker and with 2 workers.

Prints both wall times and their ratio (target >= 1.7x on 2 cores). The default cells are fake
ones that each burn one CPU for ``--cpu-s`` seconds (``fake_cells:cpu_cell``), so the ratio
measures the executor's overhead and parallelism, not a task's.

    python experiments/bench_sweep_scaling.py [--cells 12] [--cpu-s 1.0]
    python experiments/bench_sweep_scaling.py \
        --spec experiments/sweeps/kill_test_promp.toml                    # 12 real cells
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO / "tests" / "benchmark"))  # fake_cells, forwarded to the workers

from fake_cells import fake_resolver  # noqa: E402
from resbench.sweeps.executors import LocalExecutor  # noqa: E402
from resbench.sweeps.plan import Resolver, resolve_all, sweep_resolver  # noqa: E402
from resbench.sweeps.run import run_sweep  # noqa: E402
from resbench.sweeps.spec import SweepSpec  # noqa: E402


def timed_sweep(spec: SweepSpec, workers: int, cell_fn: str, resolver: Resolver) -> float:
    with tempfile.TemporaryDirectory(prefix="resbench-scaling-") as out:
        t0 = time.perf_counter()
        res = run_sweep(spec, out, LocalExecutor(workers), cell_fn=cell_fn, resolver=resolver)
        wall = time.perf_counter() - t0
    if res.n_failed:
        raise SystemExit(f"{res.n_failed} cells failed; the timing is meaningless")
    return wall


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cells", type=int, default=12)
    ap.add_argument("--cpu-s", type=float, default=1.0, help="CPU seconds per fake cell")
    ap.add_argument("--cell-fn", default=None,
                    help="default: fake_cells:cpu_cell, or resbench.runner:run_cell with --spec")
    ap.add_argument("--spec", help="a sweep TOML of real cells instead of the fake ones")
    args = ap.parse_args()
    if args.spec:
        spec = SweepSpec.from_toml(args.spec)
        cell_fn = args.cell_fn or "resbench.runner:run_cell"
        resolver: Resolver = sweep_resolver
        n = len(resolve_all(spec, resolver))  # resolving maps aliases and drops duplicates
        print(f"{n} cells of {args.spec} on {os.cpu_count()} cores")
    else:
        os.environ["FAKE_CPU_S"] = str(args.cpu_s)
        spec = SweepSpec(tasks=("fake-v1",), methods=("cpu",), backends=("none",),
                         seeds=tuple(range(args.cells)), train_episodes=5)
        cell_fn = args.cell_fn or "fake_cells:cpu_cell"
        resolver = fake_resolver  # fake names, which the registries do not know
        print(f"{args.cells} cells of {args.cpu_s:g} CPU-s each on {os.cpu_count()} cores")
    t1 = timed_sweep(spec, 1, cell_fn, resolver)
    print(f"  1 worker : {t1:6.2f} s")
    t2 = timed_sweep(spec, 2, cell_fn, resolver)
    print(f"  2 workers: {t2:6.2f} s")
    ratio = t1 / t2
    print(f"  speed-up : {ratio:.2f}x (target >= 1.7x) -> {'PASS' if ratio >= 1.7 else 'FAIL'}")
    return 0 if ratio >= 1.7 else 1


if __name__ == "__main__":
    sys.exit(main())
