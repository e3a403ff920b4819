"""``benchmark bench solver-iterations``: what fewer constraint-solver iterations change in a
task's reference teacher, and what they save — the first half of the rule that picks each
task × engine default.

The rule (kept in ``results/README.md``): a task × engine takes the fewest iterations at which
(1) the reference teacher's outcomes on ≥ 100 training-seed episodes are those of today's
count, every episode the same, and (2) the learner's outcome is not worse, paired on ≥ 3
seeds no study uses (prior alone and residual-PPO final score, with the paired difference's
CI: ``benchmark run`` of those seeds with ``--set task.<engine>_solver_iterations=N``); if no
count below today's passes both, today's stays. This command measures (1) and the speed.

Block insertion has no scripted teacher (its demonstrations are kinematic): it runs its reference
controller, the ProMP with a hand-written integral residual (``resbench.bench.insertion_reference``,
``REFERENCE_TEACHERS``), which inserts on about 70 % of episodes.

Per count (the first is the reference) the noise-free teacher runs the same episodes from the
same resets — the protocol's training seeds of root 0, the strategy drawn as ``benchmark bench
hand-task`` draws it — in an env built with ``task.<engine>_solver_iterations = count`` (a task
config field, passed to the engine; nothing is patched). Per episode it keeps success and the
task's end-of-episode metrics; per count, how many episodes end as the reference's and the
largest metric differences. Then the env's and the raw engine's step rates in ``rounds`` rounds
that visit every count in turn (side by side on one machine; the best round is kept).

The result file is rewritten atomically after each count, and a count already in it (same
task, engine, reference and seeds) is not run again: an interrupted measurement resumes.
"""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Callable

import numpy as np

from resbench.bench.hand_task import METRICS, step_rates, teacher_episodes
from resbench.core.entry_points import load_entry_point
from resbench.protocol import Protocol
from resbench.results.records import write_json_atomic
from resbench.tasks.env import TaskEnv
from resbench.tasks.registry import resolve

DEFAULT_COUNTS = {"sapien": (20, 10, 8, 6, 4), "pybullet": (50, 20, 10, 5)}
"""Counts measured by default, today's (the engine's default) first."""
RULE_EPISODES = 100
"""Teacher episodes the rule asks for."""


REFERENCE_TEACHERS = {"block-insertion-v1": "resbench.bench.insertion_reference:make_teacher"}
"""The reference controller of a task without a scripted teacher (block insertion's
demonstrations are kinematic): ``resbench.bench.insertion_reference``."""


def teacher_entry_point(task: str) -> str:
    """The entry point of ``task``'s reference teacher: its registered teacher, else its entry
    in ``REFERENCE_TEACHERS``; ``ValueError`` for a task with neither."""
    spec = resolve(task)
    entry = spec.teacher_entry_point or REFERENCE_TEACHERS.get(spec.id, "")
    if not entry:
        raise ValueError(f"task {spec.id} has no scripted teacher (teacher_entry_point) and no "
                         f"reference controller; the teacher half of the rule needs one")
    return entry


def build(task: str, backend: str, iterations: int):
    """The env of ``task`` with its engine built at ``iterations`` (a config override) and its
    reference teacher (``teacher_entry_point``)."""
    entry = teacher_entry_point(task)
    env = TaskEnv(resolve(task).id, backend,
                  overrides={f"{backend}_solver_iterations": iterations})
    return env, load_entry_point(entry)(env.task)


def compare(ref: list[dict], res: list[dict]) -> dict:
    """How a count's episodes differ from the reference count's, episode by episode."""
    out = {"success_rate": float(np.mean([e["success"] for e in res])),
           "same_outcome": int(sum(a["success"] == b["success"] for a, b in zip(ref, res))),
           "episodes": len(res)}
    out["teacher_rule"] = bool(out["same_outcome"] == len(ref) and len(ref) >= RULE_EPISODES)
    for k in METRICS:
        if k in res[0]:
            d = np.abs([a[k] - b[k] for a, b in zip(ref, res)])
            out[f"{k}_abs_diff_median"] = float(np.median(d))
            out[f"{k}_abs_diff_max"] = float(np.max(d))
    return out


def _previous(path: Path, head: dict) -> dict:
    """The counts of an earlier result file of the same measurement (else none)."""
    import json
    try:
        old = json.loads(path.read_text())
    except (OSError, ValueError):
        return {}
    same = all(old.get(k) == v for k, v in head.items())
    return old.get("counts", {}) if same else {}


def measure(task: str, backend: str, counts: list[int], episodes: int, rounds: int,
            speed_episodes: int, out: Path | str,
            say: Callable[[str], None] = print) -> dict:
    """The measurement of the module docstring, written to ``out`` (JSON) as it goes."""
    out = Path(out)
    seeds = Protocol().train_seeds(0, episodes)
    head = {"task": resolve(task).id, "backend": backend, "reference": counts[0],
            "seeds": seeds}
    result = {**head, "seed_source": "Protocol().train_seeds(0, episodes)",
              "rule_episodes": RULE_EPISODES, "counts": _previous(out, head)}
    envs = {}
    try:
        for n in counts:
            envs[n] = build(task, backend, n)
            if str(n) in result["counts"] and "episodes_detail" in result["counts"][str(n)]:
                say(f"{backend} {n} iterations: kept from {out}")
                continue
            env, teacher = envs[n]
            t0 = time.perf_counter()
            eps = teacher_episodes(env, teacher, seeds)
            ref = result["counts"].get(str(counts[0]), {}).get("episodes_detail", eps)
            row = {**compare(ref, eps), "teacher_wall_s": time.perf_counter() - t0,
                   "load_average_1min": os.getloadavg()[0], "episodes_detail": eps,
                   "timing": []}
            result["counts"][str(n)] = row
            write_json_atomic(out, result)
            say(f"{backend} {n} iterations: success {row['success_rate']:.2f}, same outcome "
                f"{row['same_outcome']}/{row['episodes']}"
                + "".join(f", {k} {v:.3g}" for k, v in row.items() if k.endswith("_max")))
        for r in range(rounds):
            for n, (env, teacher) in envs.items():
                s = {**step_rates(env, teacher, speed_episodes),
                     "load_average_1min": os.getloadavg()[0]}
                result["counts"][str(n)]["timing"].append(s)
                say(f"round {r}: {n} iterations: env {s['env_steps_per_s']:.0f} steps/s, raw "
                    f"{s['raw_steps_per_s']:.0f} steps/s")
    finally:
        for env, _ in envs.values():
            env.close()
    ref_timing = result["counts"][str(counts[0])]["timing"]
    for n in counts:
        row = result["counts"][str(n)]
        if row["timing"] and ref_timing:
            row["best_env_steps_per_s"] = max(t["env_steps_per_s"] for t in row["timing"])
            row["env_speedup"] = row["best_env_steps_per_s"] / max(
                t["env_steps_per_s"] for t in ref_timing)
    passing = [n for n in counts[1:] if result["counts"][str(n)]["teacher_rule"]]
    result["fewest_passing_teacher_rule"] = min(passing) if passing else None
    write_json_atomic(out, result)
    return result


def table(result: dict) -> list[str]:
    """Markdown lines: one row per count, most iterations first."""
    lines = [f"| {result['backend']} iterations | teacher success | same outcome as "
             f"{result['reference']} | env steps/s (best) | env speed-up |",
             "|---|---:|---:|---:|---:|"]
    for n, row in sorted(result["counts"].items(), key=lambda kv: -int(kv[0])):
        rate = row.get("best_env_steps_per_s")
        lines.append(f"| {n} | {row['success_rate']:.2f} | {row['same_outcome']}/"
                     f"{row['episodes']} | {f'{rate:.0f}' if rate else '-'} | "
                     f"{row.get('env_speedup', float('nan')):.2f} |")
    return lines
