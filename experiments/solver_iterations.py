"""The constraint solver's iterations on block insertion: what fewer iterations change in the
insertion, and what they save (issue: block-insertion study, the wall time).

    python experiments/solver_iterations.py [--backend sapien] [--iterations 20 10 4]
                                            [--episodes 20] [--rounds 3] [--json F]

The iterations are SAPIEN's position iterations (``SOLVER_POSITION_ITERATIONS``, the library's
20; PhysX's own default is 4, SAPIEN's 10) or PyBullet's ``numSolverIterations``
(``SOLVER_ITERATIONS``, the library's 50, PyBullet's default). Both engines simulate the arm in
reduced coordinates, so the joints themselves are exact at any count: the iterations resolve the
contacts (and joint limits). For each count (the first is the reference), the same episodes from
the same resets (seeds 1000, 1001, ...; not the study's): the ProMP alone, then the scripted
integral residual of ``experiments/scripted_residual.py`` (gain 0.5 from policy step 60). Per
episode it records success, the tip's final lateral error and depth, the deepest penetration
between the arm (with its held block) and the target block over the episode, the largest contact
normal force, and the tip's distance at the end from where the reference count put it. Then it times
the env and the replay of its own torques (``resbench.bench.env_speed.bench_env``, paired
rounds along the scripted demonstration). Each count is applied by patching the engine module's
constant before the env is built, so the library is not changed.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import time
from pathlib import Path

import numpy as np

from resbench.baselines.priors.nominal import NominalPolicy
from resbench.baselines.priors.promp import ProMP
from resbench.tasks.block_insertion import ROBOT, TARGET
from resbench.tasks.env import TaskEnv


def _sibling(name: str):
    """The module ``experiments/<name>.py`` beside this one (the experiments are not a
    package)."""
    path = Path(__file__).resolve().parent / f"{name}.py"
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


scripted = _sibling("scripted_residual")


def run_episode(env, nominal, seed: int, gain: float, start: int) -> dict:
    """One episode of ``scripted_residual.run_episode`` (``gain`` 0: the ProMP alone), with the
    contact extremes between the arm and the target read after every policy step."""
    extremes = {"sep": np.inf, "force": 0.0}

    def read_contacts() -> None:
        for c in env.engine.contacts(ROBOT, TARGET):
            extremes["sep"] = min(extremes["sep"], c.separation)
            extremes["force"] = max(extremes["force"], c.normal_force)
    t0 = time.perf_counter()
    obs, info = scripted.run_episode(env, nominal, seed, gain, start, read_contacts)
    wall = time.perf_counter() - t0
    min_sep = extremes["sep"]
    return {"seed": seed, "success": bool(info["success"]), "lateral_mm": info["lateral_mm"],
            "depth_mm": info["depth_mm"], "tip": obs[:3].astype(float).tolist(),
            "min_separation_mm": 1e3 * min_sep if np.isfinite(min_sep) else None,
            "max_normal_force_n": extremes["force"], "wall_s": wall,
            "steps": env.task.max_episode_steps}


def _constant(backend: str):
    """The engine module and the name of its iteration constant (read when an engine is built)."""
    if backend == "sapien":
        import resbench.tasks.sim.sapien_engine as module
        return module, "SOLVER_POSITION_ITERATIONS"
    if backend == "pybullet":
        import resbench.tasks.sim.pybullet_engine as module
        return module, "SOLVER_ITERATIONS"
    raise ValueError(f"unknown backend {backend!r}: use sapien or pybullet")


def get_iterations(backend: str) -> int:
    """The iteration count an engine of ``backend`` is built with now."""
    module, name = _constant(backend)
    return getattr(module, name)


def set_iterations(backend: str, iterations: int) -> int:
    """Patch the engine module's constant (read when an engine is built); returns the old one."""
    module, name = _constant(backend)
    old = getattr(module, name)
    setattr(module, name, iterations)
    return old


def measure(backend: str, iterations: int, episodes: int, gain: float, start: int,
            rounds: int, promp: ProMP | None = None) -> dict:
    """The episodes (and, with ``rounds``, the timing) at ``iterations``, with ``promp``
    (default: ``scripted_residual.fit_promp()``); the engine module's constant is put back
    afterwards."""
    promp = scripted.fit_promp() if promp is None else promp
    old = set_iterations(backend, iterations)
    try:
        env = TaskEnv("block-insertion", backend)
        nominal = NominalPolicy(promp, env.task.max_episode_steps)
        out = {"backend": backend, "iterations": iterations}
        for name, g in (("promp", 0.0), ("scripted_residual", gain)):
            out[name] = [run_episode(env, nominal, 1000 + i, g, start) for i in range(episodes)]
        env.close()
        if rounds:
            from resbench.bench.env_speed import bench_env
            speed = bench_env(backend, 12.0, rounds)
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
        tip_mm = [1e3 * np.linalg.norm(np.subtract(e["tip"], r["tip"]))
                  for e, r in zip(eps, ref_eps)]
        s[name] = {
            "success_rate": float(np.mean([e["success"] for e in eps])),
            "same_outcome_as_reference": int(sum(e["success"] == r["success"]
                                                 for e, r in zip(eps, ref_eps))),
            "episodes": len(eps),
            "tip_end_distance_to_reference_mm_median": float(np.median(tip_mm)),
            "tip_end_distance_to_reference_mm_max": float(np.max(tip_mm)),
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
    promp = scripted.fit_promp()
    results = [measure(args.backend, n, args.episodes, args.gain, args.start, args.rounds, promp)
               for n in args.iterations]
    rows = [summary(results[0], r) for r in results]
    for row in rows:
        print(json.dumps(row))
    if args.json:
        from resbench.results.records import write_json_atomic
        write_json_atomic(Path(args.json), {"summary": rows, "episodes": results})


if __name__ == "__main__":
    main()
