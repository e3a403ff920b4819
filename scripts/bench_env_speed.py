"""Simulated seconds per wall-clock second: the full env vs raw engine stepping, per engine.

For each engine, in one run:
- ``env``: ``TaskEnv("block-insertion")`` stepping the nominal hold action (Cartesian impedance
  at 1 kHz + physics, observation/reward at 10 Hz) — the cost a method pays;
- ``raw``: the same scene (built by the same task, same episode) stepped with ``engine.step()``
  only, the controller's first torque held constant by the engine;
- ``ratio`` = env / raw (target ≥ 0.80);
and ManiSkill3's CPU ``PegInsertionSide-v1`` (its own physics rate) for reference.

    python scripts/bench_env_speed.py [--seconds 6] [--engines pybullet sapien] [--no-maniskill]
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np


def bench_env(backend: str, seconds: float, repeats: int) -> dict:
    from resbench.tasks.env import TaskEnv
    env = TaskEnv("block-insertion", backend)
    obs, _ = env.reset(seed=0)
    hold = np.asarray(obs[:7], dtype=np.float64)
    n = int(round(seconds * 10))
    sim_time = n * env.task.control_substeps * env.task.physics_dt
    best_env = best_raw = float("inf")
    for _ in range(repeats):  # interleaved, best of, on a noisy machine
        env.reset(seed=0)
        t = time.perf_counter()
        for _ in range(n):
            env.step(hold)
        best_env = min(best_env, time.perf_counter() - t)
        env.reset(seed=0)
        # Same scene, same state: the controller's torque of the first step is computed once and
        # held by the engine (its zero-order hold), so the arm stands as in the env loop.
        env.task.control(env.engine)
        steps = n * env.task.control_substeps
        step = env.engine.step
        t = time.perf_counter()
        for _ in range(steps):
            step(1)
        best_raw = min(best_raw, time.perf_counter() - t)
    env.close()
    return {"engine": backend, "sim_s": sim_time,
            "env_sim_per_wall": sim_time / best_env, "raw_sim_per_wall": sim_time / best_raw,
            "ratio": best_raw / best_env,
            "env_us_per_physics_step": 1e6 * best_env / (n * 100),
            "raw_us_per_physics_step": 1e6 * best_raw / (n * 100)}


def bench_maniskill(seconds: float) -> dict:
    import gymnasium as gym
    import mani_skill.envs  # noqa: F401  (registers the envs)
    # No render device on a headless CPU machine: ManiSkill's rendering is disabled outright.
    env = gym.make("PegInsertionSide-v1", obs_mode="state", sim_backend="physx_cpu",
                   render_backend="none", render_mode=None, num_envs=1)
    env.reset(seed=0)
    base = env.unwrapped
    dt = 1.0 / base.control_freq
    n = int(round(seconds / dt))
    zero = np.zeros(env.action_space.shape, dtype=np.float32)
    t = time.perf_counter()
    for _ in range(n):
        env.step(zero)
    wall = time.perf_counter() - t
    out = {"engine": "maniskill3 PegInsertionSide-v1 (physx_cpu)", "sim_s": n * dt,
           "env_sim_per_wall": n * dt / wall, "sim_freq": base.sim_freq,
           "control_freq": base.control_freq}
    env.close()
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=6.0, help="simulated seconds per timing")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--engines", nargs="+", default=["pybullet", "sapien"])
    ap.add_argument("--no-maniskill", action="store_true")
    ap.add_argument("--json", help="also write the results here")
    args = ap.parse_args()
    rows = [bench_env(e, args.seconds, args.repeats) for e in args.engines]
    if not args.no_maniskill:
        try:
            rows.append(bench_maniskill(args.seconds))
        except Exception as e:  # reported, not hidden: ManiSkill may need a render device
            rows.append({"engine": "maniskill3 PegInsertionSide-v1", "error": repr(e)})
    print("| engine | env sim-s / wall-s | raw sim-s / wall-s | env / raw | env µs/step | raw µs/step |")
    print("|---|---:|---:|---:|---:|---:|")
    for r in rows:
        if "error" in r:
            print(f"| {r['engine']} | error: {r['error']} | | | | |")
        elif "raw_sim_per_wall" in r:
            print(f"| {r['engine']} | {r['env_sim_per_wall']:.2f} | {r['raw_sim_per_wall']:.2f} | "
                  f"{100 * r['ratio']:.0f}% | {r['env_us_per_physics_step']:.0f} | "
                  f"{r['raw_us_per_physics_step']:.0f} |")
        else:
            print(f"| {r['engine']} ({r['sim_freq']} Hz physics, {r['control_freq']} Hz control) "
                  f"| {r['env_sim_per_wall']:.2f} | | | | |")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=1)


if __name__ == "__main__":
    main()
