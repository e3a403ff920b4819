"""What one residual-PPO run costs per task and engine, measured, and projected to a budget.

For each (task, engine) it runs one real cell — ``residual-ppo`` with its default config (BC
prior on 50 teacher episodes, 2 worker processes × 8 envs, 512 env steps per PPO iteration) and
the default protocol — at ``--steps`` env steps (``train_episodes = steps / episode length``),
exactly as ``benchmark run TASK residual-ppo --train-episodes N`` does, and reads the record:

- training: env steps per second of simulation + learning (``env_steps_per_s``), and its split
  into ``sim_time_s`` (batched env steps and resets in the workers) and ``learn_time_s`` (policy
  inference in the rollout, prior, σ(s), the PPO update);
- evaluation: seconds per evaluated episode (curve points, scored checkpoints, the final
  50-episode score), from the record's times and episode counts;
- the projection to ``--budget`` env steps (default 200k): budget / (env steps per s) plus the
  evaluations such a run does (``max_curve_points`` curve points and ``score_checkpoints``
  checkpoints on the curve subset, then the 50-episode score), at the measured cost per episode.

    benchmark bench ppo-cost [--tasks T ...] [--engines E ...] [--steps 20000]
        [--budget 200000] [--workers 2 ...] [--seed 100] [--out DIR] [--json FILE]

Seed 100 is not a study seed. A warm teacher-dataset cache is assumed (the first run of a cell
collects its 50 teacher episodes, which the table reports as setup time). ``--json FILE`` gets
one JSON line per measurement, appended as each run ends (the file is rewritten atomically).
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

from resbench.core.atomic import atomic_write

HAND_TASKS = ("trigger-lever-v1", "write-on-paper-v1", "test-tube-rack-v1")


def measure(task: str, engine: str, steps: int, workers: int, seed: int, out: Path) -> dict:
    """Run the cell (module docstring) with its work directory under ``out``; ``cost_of`` its
    record."""
    from resbench.cell import Cell, resolve_cell
    from resbench.runner import run_cell
    from resbench.tasks.env import make_task_config

    T = make_task_config(task)[1].episode_steps
    cell = Cell(task=task, method="residual-ppo", backend=engine, seed=seed,
                train_episodes=math.ceil(steps / T),
                overrides={"method": {"workers": workers}})
    rc = resolve_cell(cell)
    t0 = time.perf_counter()
    rec = run_cell(rc, work_dir=out / f"{task}-{engine}-w{workers}")
    total = time.perf_counter() - t0
    return cost_of(rec, rc.method["config"], rc.protocol, total, task, engine, workers, T)


def cost_of(rec: dict, method_config: dict, protocol: dict, total: float, task: str,
            engine: str, workers: int, episode_steps: int) -> dict:
    """The measurement of a finished run from its record (``extra``'s times and counts), its
    resolved method config and protocol, and ``total``, the run's wall time with its final
    evaluation (module docstring)."""
    x = rec["extra"]
    m = method_config
    p = protocol
    n_eval_train = len(rec["curve"]) * p["curve_episodes"] + \
        len(x.get("checkpoints", [])) * p["curve_episodes"]
    final_eval_s = total - x["wall_time_s"]
    per_episode_s = (x["eval_time_s"] + final_eval_s) / (n_eval_train + p["eval_episodes"])
    setup_s = x["wall_time_s"] - x["sim_time_s"] - x["learn_time_s"] - x["eval_time_s"]
    return {"task": task, "engine": engine, "workers": workers, "episode_steps": episode_steps,
            "env_steps": x["env_steps"], "env_steps_per_s": x["env_steps_per_s"],
            "sim_time_s": x["sim_time_s"], "learn_time_s": x["learn_time_s"],
            "sim_share": x["sim_time_s"] / (x["sim_time_s"] + x["learn_time_s"]),
            "eval_time_s": x["eval_time_s"] + final_eval_s, "eval_s_per_episode": per_episode_s,
            "setup_s": setup_s, "total_s": total, "success_rate": rec["success_rate"],
            "max_curve_points": m["max_curve_points"], "score_checkpoints": m["score_checkpoints"],
            "curve_episodes": p["curve_episodes"], "eval_episodes": p["eval_episodes"]}


def project(r: dict, budget: int) -> dict:
    """Wall time of a ``budget``-step run at the measured rates (setup excluded)."""
    train_s = budget / r["env_steps_per_s"]
    n_eval = (r["max_curve_points"] + r["score_checkpoints"]) * r["curve_episodes"] + \
        r["eval_episodes"]
    eval_s = n_eval * r["eval_s_per_episode"]
    return {"train_s": train_s, "eval_s": eval_s, "total_s": train_s + eval_s}


def header(steps: int, budget: int) -> list[str]:
    """The printed table's header."""
    return [f"| task | engine | workers | env steps/s | sim / learn | eval s/episode | "
            f"measured run ({steps // 1000}k) | projected {budget // 1000}k run "
            f"(train + eval) |",
            "|---|---|---:|---:|---:|---:|---:|---:|"]


def line(r: dict) -> str:
    """The printed table row of a measurement with its ``projection``."""
    pr = r["projection"]
    return (f"| {r['task']} | {r['engine']} | {r['workers']} | {r['env_steps_per_s']:.0f} | "
            f"{r['sim_share']:.0%} / {1 - r['sim_share']:.0%} | "
            f"{r['eval_s_per_episode']:.2f} | {r['total_s'] / 60:.1f} min | "
            f"{pr['total_s'] / 60:.1f} min ({pr['train_s'] / 60:.1f} + "
            f"{pr['eval_s'] / 60:.1f}) |")


def append_json_line(path: Path | str, obj: dict) -> None:
    """Append ``obj`` as one JSON line to ``path``: the file is rewritten whole, atomically, so a
    killed run leaves it as it was or with the new line."""
    path = Path(path)
    old = path.read_text() if path.exists() else ""
    with atomic_write(path) as f:
        f.write(old + json.dumps(obj) + "\n")
