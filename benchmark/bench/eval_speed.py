"""Evaluation episodes per second: one env running the seeds in turn vs the batched evaluation.

For each (task, engine), in one run and alternating (best of ``--repeats``):
- ``serial``: ``resbench.baselines.base.evaluate``, one env in this process running the
  seeds one after another (how every evaluation ran before);
- ``batched``: ``evaluate_batched`` over ``--workers`` worker processes with one env each (how
  residual PPO's curve and checkpoint evaluations, its final score and the studies'
  checkpoint scoring run now), the workers' start-up counted once per evaluation as in a run
  (``--count-startup``) or not;
- ``speedup`` = serial time / batched time, and whether the outcomes (success, return,
  length, metrics of every seed) are identical.

The default policy is stateless and reads the whole observation (the hold action plus a small
observation-dependent wobble), so its episodes differ from seed to seed; it does not solve the
task, so its episodes run to the time limit, as a trained policy's do on these tasks. It barely
touches the objects, so its physics is cheaper than a trained policy's (SAPIEN write-on-paper:
≈ 1.7 ms a step against ≈ 4.6 ms with the hand on the marker); ``--policy DIR`` times a saved
policy instead (a residual-PPO checkpoint or its ``prior/``, as ``benchmark eval`` loads it),
which grasps and writes as in a study's evaluations.

    benchmark bench eval-speed [--tasks write-on-paper-v1 ...] [--engines sapien pybullet]
        [--episodes 20] [--workers 2] [--repeats 2] [--envs-per-worker 1 ...] [--no-startup]
        [--policy DIR] [--json FILE]
"""

from __future__ import annotations

import os
import time

import numpy as np


class WobblePolicy:
    """The hold action plus 0.01 · sin(j + 10 Σ obs) per action dimension j (stateless)."""

    stateless = True

    def __init__(self, env):
        self.idx = list(env.unwrapped.hold_obs_indices)
        self.act_dim = int(env.action_space.shape[0])

    def __call__(self, obs: np.ndarray, step: int) -> np.ndarray:
        o = np.asarray(obs, dtype=np.float64)
        return o[self.idx] + 0.01 * np.sin(np.arange(self.act_dim) + 10 * o.sum())


def bench_seeds(episodes: int) -> list[int]:
    """The first ``episodes`` reset seeds of root 100's evaluation stream — as many as asked
    (the stream is prefix-stable: for up to 50 they are the protocol's set), so the rates divide
    by the episodes that ran."""
    from resbench.protocol import Protocol
    return Protocol(eval_episodes=episodes, curve_episodes=min(10, episodes)).eval_seeds(100)


def bench(task: str, backend: str, episodes: int, workers: int, repeats: int,
          count_startup: bool, envs_per_worker: int = 1, policy_dir: str | None = None) -> dict:
    from resbench.baselines.base import evaluate, evaluate_batched
    from resbench.baselines.envs.batch import WorkerPool
    from resbench.core.config import to_dict
    from resbench.tasks.env import EnvSpec, make_task

    seeds = bench_seeds(episodes)
    if policy_dir is None:
        spec_, t = make_task(task)
        spec = EnvSpec(spec_.entry_point, to_dict(t.config), backend)
        env = spec()
        policy = WobblePolicy(env)
    else:                              # a saved policy, loaded as `benchmark eval` loads it
        from resbench.evaluate import PolicyError, load, locate_policy, resolve_eval_cell
        from resbench.runner import make_env_factory
        ref = locate_policy(policy_dir)
        rc = resolve_eval_cell(task, backend, 100, ref, None, {})
        spec = make_env_factory(rc)
        policy = load(ref, rc, spec)
        env = spec()
        if not getattr(policy, "stateless", False):
            env.close()
            raise PolicyError(f"{policy_dir}: its policy is not stateless, so it cannot be "
                              f"evaluated batched; pick a residual-PPO or BC policy")
    best_serial = best_batched = float("inf")
    same = True
    try:
        for _ in range(repeats):
            t0 = time.perf_counter()
            serial = evaluate(env, policy, seeds)
            best_serial = min(best_serial, time.perf_counter() - t0)
            t0 = time.perf_counter()
            pool = WorkerPool(spec, [envs_per_worker] * workers, wrist_of=None)
            t1 = time.perf_counter()
            try:
                batched = evaluate_batched(pool, policy, seeds)
            finally:
                pool.close()
            best_batched = min(best_batched, time.perf_counter() - (t0 if count_startup else t1))
            same &= [o.to_record() for o in batched] == [o.to_record() for o in serial]
    finally:
        env.close()
    steps = sum(o.length for o in serial)
    return {"task": task, "backend": backend, "episodes": episodes, "env_steps": steps,
            "workers": workers, "envs_per_worker": envs_per_worker, "serial_s": best_serial,
            "batched_s": best_batched,
            "serial_episodes_per_s": episodes / best_serial,
            "batched_episodes_per_s": episodes / best_batched,
            "speedup": best_serial / best_batched, "identical_outcomes": bool(same),
            "worker_startup_counted": count_startup, "policy": policy_dir or "wobble",
            "load_average_1min": os.getloadavg()[0]}


def line(row: dict) -> str:
    """The printed line of one ``bench`` row."""
    return (f"{row['task']} {row['backend']}: {row['episodes']} episodes serial "
            f"{row['serial_s']:.1f} s, batched over {row['workers']} workers x "
            f"{row['envs_per_worker']} envs {row['batched_s']:.1f} s ({row['speedup']:.2f}x), "
            f"identical outcomes: {row['identical_outcomes']} (load "
            f"{row['load_average_1min']:.2f})")
