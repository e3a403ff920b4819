"""Measure a hand task on one engine: the scripted teacher's success at each noise level, env
steps per second next to raw engine stepping of the same scene, and a still frame.

    benchmark bench hand-task trigger-lever --backend pybullet --episodes 100 \
        --out results/hand_tasks

Writes ``<out>/<task>-<backend>.json`` (atomically) and, where the engine can render here,
``<out>/<task>-<backend>.png``. Teacher episodes use the protocol's training seeds of root 0
(never an evaluation episode); the noise is added to the teacher's actions exactly as
``benchmark demos`` does (``resbench.tasks.demos.collect``).

``teacher_episodes`` (the noise-free teacher's episodes one by one, with the task's
end-of-episode metrics) and ``step_rates`` are the parts other measurements of a hand task's
teacher reuse (``benchmark bench solver-iterations`` runs them at several solver iteration
counts).
"""

from __future__ import annotations

import json
import os
import time
from typing import Callable
from pathlib import Path

import numpy as np

from resbench.core.entry_points import load_entry_point
from resbench.protocol import Protocol
from resbench.results.records import write_json_atomic
from resbench.tasks.env import TaskEnv
from resbench.tasks.registry import resolve
from resbench.tasks.sim.base import RenderUnavailable

NOISES = (0.0, 0.005, 0.01, 0.02)
"""Teacher action noise levels (std, action units) whose success ``measure`` reports."""
METRICS = ("max_tip_error", "coverage", "tip_error", "pos_error_mm", "lateral_mm", "depth_mm")
"""End-of-episode info entries ``teacher_episodes`` keeps per episode (those the task reports)."""


def teacher_success(env: TaskEnv, teacher, seeds: list[int], noise: float) -> dict:
    """Success rate, per strategy, of noisy teacher episodes (noise std in action units)."""
    by_strategy: dict[str, list[bool]] = {}
    low, high = env.action_space.low, env.action_space.high
    for i, seed in enumerate(seeds):
        rng = np.random.default_rng(np.random.SeedSequence([seed, int(round(noise * 1e6))]))
        env.reset(seed=seed)
        strategy = teacher.strategies[int(rng.integers(len(teacher.strategies)))]
        teacher.reset(env, strategy, rng)
        done, step, info = False, 0, {}
        while not done:
            a = teacher.act(env, step)
            a = np.clip(a + rng.normal(0.0, noise, a.shape), low, high)
            _, _, term, trunc, info = env.step(a)
            step += 1
            done = term or trunc
        by_strategy.setdefault(strategy, []).append(bool(info["success"]))
    every = [s for v in by_strategy.values() for s in v]
    return {"noise": noise, "episodes": len(every), "success_rate": float(np.mean(every)),
            "per_strategy": {k: {"episodes": len(v), "success_rate": float(np.mean(v))}
                             for k, v in sorted(by_strategy.items())}}


def teacher_episodes(env: TaskEnv, teacher, seeds: list[int]) -> list[dict]:
    """The noise-free teacher from each seed's reset (its strategy drawn as ``teacher_success``
    draws it): success, steps and the end's ``METRICS``."""
    out = []
    for seed in seeds:
        rng = np.random.default_rng(np.random.SeedSequence([seed, 0]))
        env.reset(seed=seed)
        strategy = teacher.strategies[int(rng.integers(len(teacher.strategies)))]
        teacher.reset(env, strategy, rng)
        done, step, info = False, 0, {}
        while not done:
            _, _, term, trunc, info = env.step(teacher.act(env, step))
            step += 1
            done = term or trunc
        out.append({"seed": seed, "strategy": strategy, "success": bool(info["success"]),
                    "steps": step, **{k: float(info[k]) for k in METRICS if k in info}})
    return out


def step_rates(env: TaskEnv, teacher, episodes: int = 6) -> dict:
    """Env steps/s of teacher episodes, and raw stepping of the same episodes: the recorded
    actions replayed from the same resets straight into the task's controller and
    ``engine.step`` (no observation, evaluation or reward), so both move the same way."""
    plans, env_time, n = [], 0.0, 0
    for ep in range(episodes):
        env.reset(seed=ep)
        teacher.reset(env, teacher.strategies[ep % len(teacher.strategies)],
                      np.random.default_rng(ep))
        actions, t0 = [], time.perf_counter()
        for step in range(env.task.max_episode_steps):
            a = teacher.act(env, step)
            actions.append(a)
            env.step(a)
        env_time += time.perf_counter() - t0
        n += len(actions)
        plans.append(actions)
    raw_time, sub, task, engine = 0.0, env.task.control_substeps, env.task, env.engine
    for ep, actions in enumerate(plans):
        env.reset(seed=ep)
        t0 = time.perf_counter()
        for a in actions:
            task.apply_action(engine, np.asarray(a, dtype=np.float64))
            for _ in range(sub):
                task.control(engine)
                engine.step(1)
        raw_time += time.perf_counter() - t0
    return {"env_steps_per_s": n / env_time, "raw_steps_per_s": n / raw_time,
            "env_over_raw": raw_time / env_time, "physics_steps_per_env_step": sub,
            "note": "raw = the same teacher actions replayed without observe/evaluate/reward "
                    "(the teacher's own planning time counts in the env rate)"}


def result_path(out: Path | str, task_id: str, backend: str) -> Path:
    """Where ``measure`` writes its JSON (``--skip-teacher`` / ``--skip-speed`` read it)."""
    return Path(out) / f"{task_id}-{backend}.json"


def measure(task: str, backend: str, episodes: int, out: Path | str,
            skip_teacher: bool = False, skip_speed: bool = False,
            say: Callable[[str], None] = lambda m: print(m, flush=True)) -> dict:
    """The teacher rows at ``NOISES`` (or, with ``skip_teacher``, those of the result file
    there), the speed row (likewise ``skip_speed``) and the frame; writes the result to
    ``result_path`` and returns it. ``say`` gets a line per teacher row and the speed row."""
    spec = resolve(task)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    env = TaskEnv(spec.id, backend)
    teacher = load_entry_point(spec.teacher_entry_point)(env.task)
    seeds = Protocol().train_seeds(0, episodes)
    result = {"task": spec.id, "backend": backend, "engine_version": env.engine.version,
              "seeds": "Protocol().train_seeds(0, n)", "teacher": [], "speed": None}
    previous = result_path(out, spec.id, backend)
    if skip_teacher:
        result["teacher"] = json.loads(previous.read_text())["teacher"]
    for noise in () if skip_teacher else NOISES:
        t0 = time.perf_counter()
        row = teacher_success(env, teacher, seeds, noise)
        row["wall_s"] = time.perf_counter() - t0
        result["teacher"].append(row)
        say(f"{spec.id} {backend} noise {noise}: success {row['success_rate']:.2f} "
            f"{row['per_strategy']} ({row['wall_s']:.0f} s)")
    if skip_speed:
        result["speed"] = json.loads(previous.read_text())["speed"]
    else:
        result["speed"] = step_rates(env, teacher)
        result["speed"]["load_average_1min"] = os.getloadavg()[0]
    say(f"speed: {result['speed']}")
    env.close()
    try:
        frame_env = TaskEnv(spec.id, backend, render_mode="rgb_array")
        frame_env.reset(seed=seeds[0])
        teacher = load_entry_point(spec.teacher_entry_point)(frame_env.task)
        teacher.reset(frame_env, teacher.strategies[0], np.random.default_rng(0))
        for step in range(int(0.6 * frame_env.task.max_episode_steps)):  # during the pull
            frame_env.step(teacher.act(frame_env, step))
        import matplotlib.pyplot as plt

        plt.imsave(out / f"{spec.id}-{backend}.png", frame_env.render())
        frame_env.close()
        result["frame"] = f"{spec.id}-{backend}.png"
    except RenderUnavailable as e:
        result["frame"] = f"not rendered: {e}"
    write_json_atomic(previous, result)
    return result
