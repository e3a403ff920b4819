"""The constraint solver's iterations on block insertion: what fewer iterations change in the
insertion, and what they save (issue: block-insertion study, the wall time).

    python scripts/solver_iterations.py [--backend sapien] [--iterations 20 10 4]
                                        [--episodes 20] [--rounds 3] [--json F]

The iterations are SAPIEN's position iterations (``SOLVER_POSITION_ITERATIONS``, the library's
20; PhysX's own default is 4, SAPIEN's 10) or PyBullet's ``numSolverIterations``
(``SOLVER_ITERATIONS``, the library's 50, PyBullet's default). Both engines simulate the arm in
reduced coordinates, so the joints themselves are exact at any count: the iterations resolve the
contacts (and joint limits). For each count (the first is the reference), the same episodes from
the same resets (seeds 1000, 1001, ...; not the study's): the ProMP alone, then the scripted
integral residual of ``scripts/scripted_residual.py`` (gain 0.5 from policy step 60). Per episode
it records success, the tip's final lateral error and depth, the deepest penetration between the
arm (with its held block) and the target block over the episode, the largest contact normal
force, and the tip's distance at the end from where the reference count put it. Then it times
the env and the replay of its own torques (``scripts/bench_env_speed.py``'s ``bench_env``, paired
rounds along the scripted demonstration). Each count is applied by patching the engine module's
constant before the env is built, so the library is not changed.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

import importlib.util
from resbench.baselines.nominal import NominalPolicy
from resbench.baselines.promp import ProMP
from resbench.tasks.block_insertion import ROBOT, TARGET, BlockInsertionConfig
from resbench.tasks.demos.block_insertion import generate_demos
from resbench.tasks.env import TaskEnv


def run_episode(env, nominal, seed: int, gain: float, start: int) -> dict:
    """One episode; ``gain`` 0 is the ProMP alone. Contact extremes are read every policy step."""
    obs, _ = env.reset(seed=seed)
    poses = nominal.reset(obs)
    u = np.zeros(3)
    min_sep, max_force = np.inf, 0.0
    t0 = time.perf_counter()
    for k in range(env.task.max_episode_steps):
        a = poses[k].copy()
        if gain and k >= start:
            err = obs[:3] - poses[k - 1][:3]
            u[:2] = np.clip(u[:2] - gain * err[:2], -0.025, 0.025)
            a[:3] += u
        obs, _, _, _, info = env.step(a)
        for c in env.engine.contacts(ROBOT, TARGET):
            min_sep = min(min_sep, c.separation)
            max_force = max(max_force, c.normal_force)
    wall = time.perf_counter() - t0
    return {"seed": seed, "success": bool(info["success"]), "lateral_mm": info["lateral_mm"],
            "depth_mm": info["depth_mm"], "tip": obs[:3].astype(float).tolist(),
            "min_separation_mm": 1e3 * min_sep if np.isfinite(min_sep) else None,
            "max_normal_force_n": max_force, "wall_s": wall,
            "steps": env.task.max_episode_steps}


def set_iterations(backend: str, iterations: int) -> int:
    """Patch the engine module's constant (read when an engine is built); returns the old one."""
    if backend == "sapien":
        import resbench.tasks.sim.sapien_engine as module
        name = "SOLVER_POSITION_ITERATIONS"
    elif backend == "pybullet":
        import resbench.tasks.sim.pybullet_engine as module
        name = "SOLVER_ITERATIONS"
    else:
        raise ValueError(f"unknown backend {backend!r}: use sapien or pybullet")
    old = getattr(module, name)
    setattr(module, name, iterations)
    return old


def _bench_env():
    path = Path(__file__).resolve().parent / "bench_env_speed.py"
    spec = importlib.util.spec_from_file_location("bench_env_speed", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.bench_env


def measure(backend: str, iterations: int, episodes: int, gain: float, start: int,
            rounds: int) -> dict:
    """The episodes (and, with ``rounds``, the timing) at ``iterations``; the engine module's
    constant is put back afterwards."""
    old = set_iterations(backend, iterations)
    try:
        promp = ProMP.fit(list(generate_demos(BlockInsertionConfig(), 20, 0)))
        env = TaskEnv("block-insertion", backend)
        nominal = NominalPolicy(promp, env.task.max_episode_steps)
        out = {"backend": backend, "iterations": iterations}
        for name, g in (("promp", 0.0), ("scripted_residual", gain)):
            out[name] = [run_episode(env, nominal, 1000 + i, g, start) for i in range(episodes)]
        env.close()
        if rounds:
            speed = _bench_env()(backend, 12.0, rounds)
            out["speed"] = {k: speed[k] for k in ("env_us_per_physics_step",
                                                  "replay_us_per_physics_step", "ratio_replay")}
    finally:
        set_iterations(backend, old)
    return out


def summary(ref: dict, res: dict) -> dict:
    s = {"backend": res["backend"], "iterations": res["iterations"], **res.get("speed", {})}
    for name in ("promp", "scripted_residual"):
        eps, ref_eps = res[name], ref[name]
        seps = [e["min_separation_mm"] for e in eps if e["min_separation_mm"] is not None]
        s[name] = {
            "success_rate": float(np.mean([e["success"] for e in eps])),
            "same_outcome_as_reference": int(sum(e["success"] == r["success"]
                                                 for e, r in zip(eps, ref_eps))),
            "episodes": len(eps),
            "tip_end_distance_to_reference_mm_median": float(np.median(
                [1e3 * np.linalg.norm(np.subtract(e["tip"], r["tip"]))
                 for e, r in zip(eps, ref_eps)])),
            "tip_end_distance_to_reference_mm_max": float(np.max(
                [1e3 * np.linalg.norm(np.subtract(e["tip"], r["tip"]))
                 for e, r in zip(eps, ref_eps)])),
            "deepest_penetration_mm": float(min(seps)) if seps else None,
            "median_episode_deepest_penetration_mm": float(np.median(seps)) if seps else None,
            "max_normal_force_n": float(max(e["max_normal_force_n"] for e in eps)),
            "ms_per_policy_step": float(1e3 * sum(e["wall_s"] for e in eps)
                                        / sum(e["steps"] for e in eps)),
        }
    return s


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--backend", choices=("sapien", "pybullet"), default="sapien")
    ap.add_argument("--iterations", type=int, nargs="+", default=None,
                    help="iteration counts, the first the reference (default: sapien 20 10 4, "
                         "pybullet 50 20 10)")
    ap.add_argument("--rounds", type=int, default=3,
                    help="paired env / replay timing rounds per count (0: no timing)")
    ap.add_argument("--episodes", type=int, default=20)
    ap.add_argument("--gain", type=float, default=0.5)
    ap.add_argument("--start", type=int, default=60)
    ap.add_argument("--json", help="also write the results here (atomically)")
    args = ap.parse_args()
    if args.iterations is None:
        args.iterations = [20, 10, 4] if args.backend == "sapien" else [50, 20, 10]
    if args.rounds < 0:
        ap.error(f"--rounds {args.rounds} must be at least 0")
    if any(n < 1 for n in args.iterations):
        ap.error(f"--iterations {args.iterations}: each count must be at least 1")
    if args.episodes < 1:
        ap.error(f"--episodes {args.episodes} must be at least 1")
    results = [measure(args.backend, n, args.episodes, args.gain, args.start, args.rounds)
               for n in args.iterations]
    rows = [summary(results[0], r) for r in results]
    for row in rows:
        print(json.dumps(row))
    if args.json:
        from resbench.results.records import write_json_atomic
        write_json_atomic(Path(args.json), {"summary": rows, "episodes": results})


if __name__ == "__main__":
    main()
