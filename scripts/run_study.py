"""The residual-SAC study of block insertion: 4 methods × 5 seeds × 50 training episodes, per
engine.

Runs ``sweeps/block_insertion_study.toml`` (or ``--spec``) for one engine at a time on the local
process pool (2 workers on 2 cores), timing each engine's whole study, then prints the scored
table (``benchmark table``) of the output directory. Resumable: rerun the same command after an
interruption and only the cells without a current record run (the printed wall time then covers
only those); records of another resolved spec or other code are kept beside and rerun, unless
``--reuse-stale``.

    python scripts/run_study.py [--engines pybullet sapien] [--out runs/study] [--workers 2]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

from resbench.results.tables import load_cells, score_table, to_markdown, write_csv, write_json
from resbench.sweeps.executors import LocalExecutor
from resbench.sweeps.progress import Progress
from resbench.sweeps.run import run_sweep
from resbench.sweeps.spec import SweepSpec
from resbench.tasks.registry import resolve

REPO = Path(__file__).resolve().parent.parent


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--spec", default=str(REPO / "sweeps" / "block_insertion_study.toml"))
    ap.add_argument("--engines", nargs="+", default=None, help="default: the spec's backends")
    ap.add_argument("--out", default="runs/study")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--baseline", default="promp", help="method the PoI compares against")
    ap.add_argument("--reuse-stale", action="store_true",
                    help="keep records of another resolved spec or other code")
    args = ap.parse_args()
    spec = SweepSpec.from_toml(args.spec)
    timings = {}
    failed = 0
    for engine in args.engines or spec.backends:
        one = dataclasses.replace(spec, backends=(engine,))
        t0 = time.perf_counter()
        res = run_sweep(one, args.out, LocalExecutor(args.workers),
                        resolve_task=lambda t: resolve(t).id, progress=Progress(),
                        reuse_stale=args.reuse_stale)
        timings[engine] = {"wall_s": time.perf_counter() - t0, "cells_run": res.ran,
                           "cells_skipped": res.skipped, "failed": res.n_failed}
        failed += res.n_failed
        print(f"{engine}: {timings[engine]}", file=sys.stderr)
    records, skipped = load_cells(args.out)
    for path, reason in skipped:  # a table that silently drops failed seeds overstates a method
        print(f"left out of the table: {path}: {reason}", file=sys.stderr)
    rows = score_table(records, baseline=args.baseline, rng_seed=0)
    print(to_markdown(rows))
    out = Path(args.out)
    # Tables beside the records directory (OUT-table.csv, ...), so they are not read as records.
    write_csv(rows, out.with_name(out.name + "-table.csv"))
    write_json(rows, out.with_name(out.name + "-table.json"))
    print("\n| engine | cells run | wall (min) |\n|---|---:|---:|")
    for engine, t in timings.items():
        print(f"| {engine} | {t['cells_run']} | {t['wall_s'] / 60:.1f} |")
    out.with_name(out.name + "-timings.json").write_text(json.dumps(timings, indent=1))
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
