"""One residual-PPO run of a study's cell with the engine's solver at another iteration count:
its wall time and its score beside the committed record's (issue: residual PPO, the 10-minute
budget; a measurement for a decision, not a record).

    python experiments/ppo_run_iterations.py RECORD.json --iterations 4 [--json F]

``RECORD.json`` is a study's record (e.g. ``results/studies/uncertainty/write-on-paper-v1/
residual-ppo/sapien/seed0-*.json``); its cell (task, method, engine, seed, training episodes,
overrides) is run again with SAPIEN's position iterations (``SOLVER_POSITION_ITERATIONS``) or
PyBullet's ``numSolverIterations`` (``SOLVER_ITERATIONS``) at ``--iterations``. A run steps its
envs in worker processes, so patching the constant in this process is not enough: the run goes
to a child Python whose ``sitecustomize`` (on ``PYTHONPATH``) sets the constant in every process
it starts, which the child checks in a spawned process before it trains. The run gets its own
demonstration cache (``RESBENCH_CACHE``) and work directory, both temporary, so nothing made
under the patched physics lands where the library's own runs look. The record it makes is
not written anywhere: its spec does not say that the physics was patched. What is kept (the
JSON): the run's final success on the protocol's 50 held-out episodes, its checkpoints'
curve-subset successes, and its time split, beside the same fields of ``RECORD.json``.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import subprocess
import sys
import tempfile
from pathlib import Path

PATCH_ENV = "RESBENCH_SCRIPT_SOLVER_ITERATIONS"
"""``<backend>:<count>``, read by the child's ``sitecustomize``."""

EXPERIMENTS = Path(__file__).resolve().parent
sys.path.insert(0, str(EXPERIMENTS))   # the experiments beside this one
from solver_iterations import get_iterations  # noqa: E402

SITECUSTOMIZE = f'''import os
_v = os.environ.get("{PATCH_ENV}")
if _v:
    from solver_iterations import set_iterations   # the experiments folder is on PYTHONPATH
    _backend, _count = _v.split(":")
    set_iterations(_backend, int(_count))
'''
"""The child's ``sitecustomize``; its ``PYTHONPATH`` also holds the experiments folder."""

KEPT = ("env_steps", "iterations", "wall_time_s", "sim_time_s", "learn_time_s", "eval_time_s",
        "env_steps_per_s", "train_success_rate", "score_last_checkpoints")


def summary(rec: dict) -> dict:
    x = rec["extra"]
    return {"success_rate": rec["success_rate"], "wall_time_s": rec.get("wall_time_s"),
            **{k: x.get(k) for k in KEPT},
            "checkpoints": [{"iteration": k["iteration"], "success_rate": k["success_rate"]}
                            for k in x.get("checkpoints") or []]}


def child(record: Path, iterations: int, work: Path, train_episodes: int | None) -> dict:
    """In the patched child: check the patch reaches a spawned process, then run the cell."""
    import dataclasses

    from resbench.cell import Cell, resolve_cell
    from resbench.runner import run_cell

    rec = json.loads(record.read_text())
    cell = Cell.from_dict(rec["cell"])
    if resolve_cell(cell).spec_hash != rec["spec_hash"]:
        raise SystemExit(f"{record}: this code resolves its cell to another spec "
                         f"({resolve_cell(cell).spec_hash} against the record's "
                         f"{rec['spec_hash']}); compare with a record of this code")
    if train_episodes is not None:                  # a shortened run (a smoke test)
        cell = dataclasses.replace(cell, train_episodes=train_episodes)
    ctx = multiprocessing.get_context("spawn")
    with ctx.Pool(1) as pool:
        seen = pool.apply(get_iterations, (cell.backend,))
    if seen != iterations or get_iterations(cell.backend) != iterations:
        raise SystemExit(f"the patch did not reach the processes: {seen} iterations in a "
                         f"spawned process, {iterations} asked for")
    out = run_cell(cell, work_dir=work)
    return {"cell": cell.to_dict(), "iterations": iterations,
            "shortened": train_episodes is not None,
            "patched_run": summary(out), "record_run": summary(rec),
            "record_iterations": "the library's (SAPIEN 20, PyBullet 50)",
            "record": str(record)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("record", type=Path)
    ap.add_argument("--iterations", type=int, required=True)
    ap.add_argument("--json", type=Path, help="write the result here (atomically)")
    ap.add_argument("--train-episodes", type=int,
                    help="shorten the run to this many training episodes (a smoke test; the "
                         "record's numbers are then not comparable)")
    ap.add_argument("--child-work", type=Path, help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.child_work is not None:
        res = child(a.record, a.iterations, a.child_work, a.train_episodes)
        print("RESULT " + json.dumps(res), flush=True)
        return
    backend = json.loads(a.record.read_text())["cell"]["backend"]
    with tempfile.TemporaryDirectory(prefix="resbench-iterations-") as tmp:
        tmp = Path(tmp)
        (tmp / "site").mkdir()
        (tmp / "site" / "sitecustomize.py").write_text(SITECUSTOMIZE)
        env = {**os.environ, PATCH_ENV: f"{backend}:{a.iterations}",
               "RESBENCH_CACHE": str(tmp / "cache"),
               "PYTHONPATH": os.pathsep.join(
                   [str(tmp / "site"), str(EXPERIMENTS)] + ([os.environ["PYTHONPATH"]]
                                          if os.environ.get("PYTHONPATH") else []))}
        proc = subprocess.run([sys.executable, __file__, str(a.record), "--iterations",
                               str(a.iterations), "--child-work", str(tmp / "work")]
                              + ([] if a.train_episodes is None
                                 else ["--train-episodes", str(a.train_episodes)]),
                              env=env, stdout=subprocess.PIPE, text=True)
        sys.stdout.write("\n".join(line for line in proc.stdout.splitlines()
                                   if not line.startswith("RESULT ")) + "\n")
        if proc.returncode:
            raise SystemExit(f"the patched run failed (exit {proc.returncode})")
        res = json.loads(next(line for line in proc.stdout.splitlines()
                              if line.startswith("RESULT "))[len("RESULT "):])
    res["record"] = a.record.as_posix()
    p, r = res["patched_run"], res["record_run"]
    print(f"{backend} at {a.iterations} iterations: success {p['success_rate']:.2f} (record "
          f"{r['success_rate']:.2f}), wall {p['wall_time_s']:.0f} s (record "
          f"{r['wall_time_s']:.0f} s), sim {p['sim_time_s']:.0f} s (record "
          f"{r['sim_time_s']:.0f} s)")
    if a.json:
        from resbench.results.records import write_json_atomic
        write_json_atomic(a.json, res)


if __name__ == "__main__":
    main()
