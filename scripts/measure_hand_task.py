"""Measure a hand task on one engine: the scripted teacher's success at each noise level, env
steps per second next to raw engine stepping of the same scene, and a still frame.

    python scripts/measure_hand_task.py trigger-lever --backend pybullet --episodes 100 \
        --out results/hand_tasks

Writes ``<out>/<task>-<backend>.json`` (atomically) and, where the engine can render here,
``<out>/<task>-<backend>.png``. Teacher episodes use the protocol's training seeds of root 0
(never an evaluation episode); the noise is added to the teacher's actions exactly as
``benchmark demos`` does (``resbench.tasks.demos.collect``).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from resbench.protocol import Protocol
from resbench.tasks.env import TaskEnv
from resbench.tasks.registry import load_entry_point, resolve
from resbench.tasks.sim.base import RenderUnavailable

NOISES = (0.0, 0.005, 0.01, 0.02)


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


def step_rates(env: TaskEnv, teacher, seconds: float = 5.0) -> dict:
    """Env steps/s of teacher episodes, and raw ``engine.step`` calls/s of the same scene with
    the same drive targets (no observation, reward, evaluation or Python control between)."""
    env.reset(seed=0)
    teacher.reset(env, teacher.strategies[0], np.random.default_rng(0))
    n, step, t0 = 0, 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        _, _, term, trunc, _ = env.step(teacher.act(env, step))
        n, step = n + 1, step + 1
        if term or trunc:
            env.reset(seed=n)
            teacher.reset(env, teacher.strategies[0], np.random.default_rng(n))
            step = 0
    env_rate = n / (time.perf_counter() - t0)
    env.reset(seed=0)
    sub = env.task.control_substeps
    k, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        env.engine.step(sub)
        k += 1
    raw_rate = k / (time.perf_counter() - t0)
    return {"env_steps_per_s": env_rate, "raw_steps_per_s": raw_rate,
            "env_over_raw": env_rate / raw_rate, "physics_steps_per_env_step": sub}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("task")
    ap.add_argument("--backend", required=True, choices=("pybullet", "sapien"))
    ap.add_argument("--episodes", type=int, default=100)
    ap.add_argument("--out", default="results/hand_tasks")
    ap.add_argument("--skip-teacher", action="store_true",
                    help="measure speed and the frame only, keeping the teacher rows of an "
                         "existing result file")
    args = ap.parse_args()
    spec = resolve(args.task)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    env = TaskEnv(spec.id, args.backend)
    teacher = load_entry_point(spec.teacher_entry_point)(env.task)
    seeds = Protocol().train_seeds(0, args.episodes)
    result = {"task": spec.id, "backend": args.backend, "engine_version": env.engine.version,
              "seeds": "Protocol().train_seeds(0, n)", "teacher": [], "speed": None}
    previous = out / f"{spec.id}-{args.backend}.json"
    if args.skip_teacher:
        result["teacher"] = json.loads(previous.read_text())["teacher"]
    for noise in () if args.skip_teacher else NOISES:
        t0 = time.perf_counter()
        row = teacher_success(env, teacher, seeds, noise)
        row["wall_s"] = time.perf_counter() - t0
        result["teacher"].append(row)
        print(f"{spec.id} {args.backend} noise {noise}: success {row['success_rate']:.2f} "
              f"{row['per_strategy']} ({row['wall_s']:.0f} s)", flush=True)
    import os

    result["speed"] = step_rates(env, teacher)
    result["speed"]["load_average_1min"] = os.getloadavg()[0]
    print(f"speed: {result['speed']}", flush=True)
    env.close()
    try:
        frame_env = TaskEnv(spec.id, args.backend, render_mode="rgb_array")
        frame_env.reset(seed=seeds[0])
        teacher = load_entry_point(spec.teacher_entry_point)(frame_env.task)
        teacher.reset(frame_env, teacher.strategies[0], np.random.default_rng(0))
        for step in range(int(0.6 * frame_env.task.max_episode_steps)):  # during the pull
            frame_env.step(teacher.act(frame_env, step))
        import matplotlib.pyplot as plt

        plt.imsave(out / f"{spec.id}-{args.backend}.png", frame_env.render())
        frame_env.close()
        result["frame"] = f"{spec.id}-{args.backend}.png"
    except RenderUnavailable as e:
        result["frame"] = f"not rendered: {e}"
    tmp = out / f".{spec.id}-{args.backend}.json.tmp"
    tmp.write_text(json.dumps(result, indent=2))
    tmp.replace(out / f"{spec.id}-{args.backend}.json")


if __name__ == "__main__":
    main()
