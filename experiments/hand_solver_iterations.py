"""The constraint solver's iterations on a hand task: what fewer iterations change in the
scripted teacher's episodes, and what they save (issue: residual PPO, the 10-minute budget).

    python experiments/hand_solver_iterations.py write-on-paper [--backend sapien]
        [--iterations 20 10 4] [--episodes 20] [--rounds 3] [--json F]

The iterations are SAPIEN's position iterations (``SOLVER_POSITION_ITERATIONS``, the library's
20; SAPIEN's own default is 10, PhysX's 4) or PyBullet's ``numSolverIterations``
(``SOLVER_ITERATIONS``, the library's 50, PyBullet's default), applied by patching the engine
module's constant before each env is built (``experiments/solver_iterations.py``'s
``set_iterations``), so the library is not changed. For each count (the first is the
reference) the noise-free teacher runs the same episodes from the same resets (the protocol's
training seeds of root 0, the strategy drawn as ``benchmark bench hand-task`` draws it:
``resbench.bench.hand_task.teacher_episodes``); per episode it keeps success and the task's
end-of-episode metrics (for write-on-paper the largest tip error along the stroke and the
stroke's coverage). Then the env's and the raw engine's
step rates (``resbench.bench.hand_task.step_rates``: the same teacher episodes, replayed
straight into the controller and ``engine.step``), in ``--rounds`` rounds that visit every count
in turn, so the counts are compared side by side on one machine; the best round is kept.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

from resbench.bench.hand_task import METRICS, step_rates, teacher_episodes
from resbench.core.entry_points import load_entry_point
from resbench.protocol import Protocol
from resbench.results.records import write_json_atomic
from resbench.tasks.env import TaskEnv
from resbench.tasks.registry import resolve

sys.path.insert(0, str(Path(__file__).resolve().parent))   # the experiments beside this one
from solver_iterations import set_iterations  # noqa: E402


def build(task: str, backend: str, iterations: int):
    """The env and its teacher, with the engine built at ``iterations``."""
    old = set_iterations(backend, iterations)
    try:
        env = TaskEnv(resolve(task).id, backend)
    finally:
        set_iterations(backend, old)
    return env, load_entry_point(resolve(task).teacher_entry_point)(env.task)


def compare(ref: list[dict], res: list[dict]) -> dict:
    """How a count's episodes differ from the reference count's, episode by episode."""
    out = {"success_rate": float(np.mean([e["success"] for e in res])),
           "same_outcome": int(sum(a["success"] == b["success"] for a, b in zip(ref, res))),
           "episodes": len(res)}
    for k in METRICS:
        if k in res[0]:
            d = np.abs([a[k] - b[k] for a, b in zip(ref, res)])
            out[f"{k}_abs_diff_median"] = float(np.median(d))
            out[f"{k}_abs_diff_max"] = float(np.max(d))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("task")
    ap.add_argument("--backend", default="sapien", choices=("sapien", "pybullet"))
    ap.add_argument("--iterations", type=int, nargs="+", default=None,
                    help="counts, the first the reference (default: SAPIEN 20 10 4, "
                         "PyBullet 50 20 10)")
    ap.add_argument("--episodes", type=int, default=20, help="teacher episodes per count")
    ap.add_argument("--rounds", type=int, default=3, help="timing rounds over all counts")
    ap.add_argument("--speed-episodes", type=int, default=4,
                    help="teacher episodes per timing (step_rates)")
    ap.add_argument("--json", help="also write the results here (atomically)")
    a = ap.parse_args()
    counts = a.iterations or ([20, 10, 4] if a.backend == "sapien" else [50, 20, 10])
    seeds = Protocol().train_seeds(0, a.episodes)
    envs = {n: build(a.task, a.backend, n) for n in counts}
    result = {"task": resolve(a.task).id, "backend": a.backend, "reference": counts[0],
              "seeds": "Protocol().train_seeds(0, n)", "counts": {}}
    eps = {}
    for n, (env, teacher) in envs.items():
        t0 = time.perf_counter()
        eps[n] = teacher_episodes(env, teacher, seeds)
        row = compare(eps[counts[0]], eps[n])
        row["teacher_wall_s"] = time.perf_counter() - t0
        result["counts"][str(n)] = {**row, "episodes_detail": eps[n], "timing": []}
        print(f"{a.backend} {n} iterations: success {row['success_rate']:.2f}, same outcome "
              f"{row['same_outcome']}/{row['episodes']}, "
              + ", ".join(f"{k} {v:.4g}" for k, v in row.items() if "abs_diff" in k), flush=True)
    for r in range(a.rounds):
        for n, (env, teacher) in envs.items():
            s = step_rates(env, teacher, a.speed_episodes)
            s["load_average_1min"] = os.getloadavg()[0]
            result["counts"][str(n)]["timing"].append(s)
            print(f"round {r}: {n} iterations: env {s['env_steps_per_s']:.0f} steps/s, raw "
                  f"{s['raw_steps_per_s']:.0f} steps/s", flush=True)
    ref_raw = max(t["raw_steps_per_s"] for t in result["counts"][str(counts[0])]["timing"])
    ref_env = max(t["env_steps_per_s"] for t in result["counts"][str(counts[0])]["timing"])
    print(f"| {a.backend} iterations | teacher success | same outcome | env steps/s (best) | "
          f"raw steps/s (best) | raw vs {counts[0]} |")
    print("|---|---:|---:|---:|---:|---:|")
    for n in counts:
        row = result["counts"][str(n)]
        raw = max(t["raw_steps_per_s"] for t in row["timing"])
        env_rate = max(t["env_steps_per_s"] for t in row["timing"])
        row["best_raw_steps_per_s"], row["best_env_steps_per_s"] = raw, env_rate
        row["raw_speedup"], row["env_speedup"] = raw / ref_raw, env_rate / ref_env
        print(f"| {n} | {row['success_rate']:.2f} | {row['same_outcome']}/{row['episodes']} | "
              f"{env_rate:.0f} | {raw:.0f} | {raw / ref_raw:.2f} |")
    for env, _ in envs.values():
        env.close()
    if a.json:
        write_json_atomic(a.json, result)


if __name__ == "__main__":
    main()
