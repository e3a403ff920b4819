"""SAPIEN at-rest joint velocity under solver settings (issue: block-insertion study, engine
fidelity): does some PhysX setting remove the false velocity the joints report at rest, and at
what cost in speed?

    python experiments/sapien_rest_velocity.py [--hold-s 3] [--seeds 0 1 2]

For each setting (TGS/PGS × velocity iterations) and seed: reset block insertion, command the
tip's start pose (hold still), run ``--hold-s`` seconds of the 1 kHz impedance loop, then report
the joints' mean reported q̇ over the last second, how far it is from the velocity their positions
show over that second (a false velocity at rest), the tip's distance to its set-point at the end
(mm), and the env's steps per second. PyBullet is measured the same way as the reference.
Settings are applied by patching the engine module's constants before the env is built, so the
library is not changed by this script. Findings: ``results/README.md`` (the false velocity is a
two-step friction limit cycle of joint 7 on both engines, sampled always at the same phase).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import resbench.tasks.sim.sapien_engine as se
from resbench.tasks.block_insertion import ROBOT
from resbench.tasks.env import TaskEnv

SETTINGS = [("pybullet", None, None), ("sapien", True, 1), ("sapien", True, 4),
            ("sapien", False, 1), ("sapien", False, 4)]


def _patch(tgs: bool, vel_iters: int):
    original = se.px.set_scene_config

    def config(**kw):
        kw["enable_tgs"] = tgs
        return original(**kw)
    se.px.set_scene_config = config
    se.SOLVER_VELOCITY_ITERATIONS = vel_iters
    return original


def measure(backend: str, seeds: list[int], hold_s: float) -> dict:
    env = TaskEnv("block-insertion-v1", backend)
    task = env.task
    try:
        qd_max, false, err, steps, wall = [], [], [], 0, 0.0
        for seed in seeds:
            obs, _ = env.reset(seed=seed)
            hold = np.asarray(obs[:7], dtype=np.float64)
            n = int(round(hold_s * task.config.policy_hz))
            last = int(round(task.config.policy_hz))
            t0 = time.perf_counter()
            qs, qds = [], []
            for k in range(n):
                obs, *_ = env.step(hold)
                if k >= n - last - 1:
                    q, qd = env.engine.get_joint_state(ROBOT)
                    qs.append(np.array(q)), qds.append(np.array(qd))
            wall += time.perf_counter() - t0
            steps += n
            # Reported velocity vs the velocity the positions show over the last second.
            moved = (qs[-1] - qs[0]) * task.config.policy_hz / last
            qd_max.append(float(np.max(np.abs(np.mean(qds[1:], axis=0)))))
            false.append(float(np.max(np.abs(np.mean(qds[1:], axis=0) - moved))))
            err.append(1e3 * float(np.linalg.norm(obs[:3] - hold[:3])))
        return {"qd_max": max(qd_max), "false": max(false), "err_mm": float(np.mean(err)),
                "steps_per_s": steps / wall}
    finally:
        env.close()


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--hold-s", type=float, default=3.0)
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    args = p.parse_args()
    print("| engine | solver | velocity iterations | mean reported qd, last s (rad/s, max joint) | "
          "reported − position-derived (rad/s) | tip error to set-point (mm) | env steps/s |")
    print("|---|---|---:|---:|---:|---:|---:|")
    for backend, tgs, vel in SETTINGS:
        original = None
        if backend == "sapien":
            original = _patch(tgs, vel)
        try:
            r = measure(backend, args.seeds, args.hold_s)
        finally:
            if original is not None:
                se.px.set_scene_config = original
                se.SOLVER_VELOCITY_ITERATIONS = 1
        solver = "—" if tgs is None else ("TGS" if tgs else "PGS")
        print(f"| {backend} | {solver} | {vel or '—'} | {r['qd_max']:.2e} | {r['false']:.2e} | "
              f"{r['err_mm']:.3f} | {r['steps_per_s']:.1f} |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
