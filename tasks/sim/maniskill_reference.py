"""ManiSkill3's own peg insertion, stepped for ``benchmark bench env-speed``'s reference row: the
same PhysX CPU engine as the suite's SAPIEN adapter, through ManiSkill's env (imported here,
behind the engine boundary, since ManiSkill imports SAPIEN)."""

from __future__ import annotations

import time

import numpy as np


def time_peg_insertion(seconds: float) -> dict:
    """``PegInsertionSide-v1`` (state observations, physx_cpu, no rendering) stepped with zero
    actions for ``seconds`` of simulated time: simulated seconds per wall second."""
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
