"""A scripted residual on block insertion: is the task solvable by a residual of this form?

From the variance gate's opening step (60 of 120) on, the residual integrates the tip's lateral
error to the nominal set-point, u ← clip(u − k · (p_tip − p_nom)_xy, ±2.5 cm), and adds it to the
ProMP's set-point (p_des = p_nom + u) — a hand-written integral term, no learning. Prints the
success of each episode and the rate. Not a method of the benchmark: a reference point for what
a learned residual could reach.

    python experiments/scripted_residual.py [--backend pybullet] [--gain 0.5] [--start 60] [--episodes 10]
"""

from __future__ import annotations

import argparse
from typing import Callable

import numpy as np

from resbench.baselines.priors.nominal import NominalPolicy
from resbench.baselines.priors.promp import ProMP
from resbench.tasks.block_insertion import BlockInsertionConfig
from resbench.tasks.demos.block_insertion import generate_demos
from resbench.tasks.env import TaskEnv


def fit_promp() -> ProMP:
    """The ProMP of 20 scripted demonstrations (seed 0) of the default task."""
    return ProMP.fit(list(generate_demos(BlockInsertionConfig(), 20, 0)))


def run_episode(env, nominal: NominalPolicy, seed: int, gain: float, start: int,
                after_step: Callable[[], None] | None = None) -> tuple[np.ndarray, dict]:
    """One episode from the reset of ``seed``: the ProMP's set-points (conditioned on the
    episode's start) with the integral correction from policy step ``start`` on (``gain`` 0: the
    ProMP alone); ``after_step()`` is called after every env step. Returns the last observation
    and info."""
    obs, _ = env.reset(seed=seed)
    poses = nominal.reset(obs)
    u = np.zeros(3)
    for k in range(env.task.max_episode_steps):
        a = poses[k].copy()
        if k >= start:
            err = obs[:3] - poses[k - 1][:3]
            u[:2] = np.clip(u[:2] - gain * err[:2], -0.025, 0.025)
            a[:3] += u
        obs, _, _, _, info = env.step(a)
        if after_step is not None:
            after_step()
    return obs, info


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--backend", default="pybullet")
    ap.add_argument("--gain", type=float, default=0.5, help="integral gain k per policy step")
    ap.add_argument("--start", type=int, default=60, help="first corrected policy step")
    ap.add_argument("--episodes", type=int, default=10)
    args = ap.parse_args()
    env = TaskEnv("block-insertion", args.backend)
    nominal = NominalPolicy(fit_promp(), env.task.max_episode_steps)
    successes = []
    for i in range(args.episodes):
        _, info = run_episode(env, nominal, 1000 + i, args.gain, args.start)
        successes.append(info["success"])
        print(f"episode {i}: success {info['success']}, lateral {info['lateral_mm']:.1f} mm, "
              f"depth {info['depth_mm']:.1f} mm")
    print(f"success rate {np.mean(successes):.2f} over {args.episodes} episodes")
    env.close()


if __name__ == "__main__":
    main()
