"""Cheap envs for the residual-PPO tests, importable by worker processes without torch.

- ``make_toy_reach(T)``: the two-link ``toy-reach`` task (``tests/tasks/toy_reach.py``) on
  PyBullet with T-step episodes;
- ``PointMass``: a 1-D point mass in pure numpy (no engine), for PPO runs that take seconds.
"""

from __future__ import annotations

import functools
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tasks"))
import toy_reach  # noqa: E402  (tests/tasks/toy_reach.py)

from resbench.tasks.env import TaskEnv  # noqa: E402


def _toy_reach(T: int, backend: str) -> TaskEnv:
    return TaskEnv(toy_reach.ToyReachTask(toy_reach.ToyReachConfig(episode_steps=T)), backend)


def make_toy_reach(T: int = 20, backend: str = "pybullet"):
    """A picklable factory of toy-reach envs."""
    return functools.partial(_toy_reach, T, backend)


class PointMass(gym.Env):
    """x' = x + 0.25 a, a ∈ [−1, 1]; goal g ~ U(−1, 1), x0 ~ U(−0.1, 0.1); obs (x, g, t/T);
    reward −|x' − g|; success |x − g| < 0.05 at the last of ``T`` steps. The "wrist" is (x, 0, 0).
    ``success_possible`` is False from the first step with |x| > ``lost_beyond`` on (a per-step
    bound, as the hand tasks' tracking tolerances).
    """

    def __init__(self, T: int = 10, lost_beyond: float = np.inf):
        self.T = T
        self.lost_beyond = lost_beyond
        self.lost = False
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (3,), np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)
        self.spec = gym.envs.registration.EnvSpec("PointMass-v0", max_episode_steps=T)
        self.x = self.g = 0.0
        self.t = 0

    def _obs(self) -> np.ndarray:
        return np.array([self.x, self.g, self.t / self.T], dtype=np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.g = float(self.np_random.uniform(-1, 1))
        self.x = float(self.np_random.uniform(-0.1, 0.1))
        self.t = 0
        self.lost = False
        return self._obs(), {}

    def step(self, action):
        a = float(np.clip(np.asarray(action).reshape(-1)[0], -1, 1))
        self.x += 0.25 * a
        self.t += 1
        err = abs(self.x - self.g)
        done = self.t >= self.T
        self.lost = self.lost or abs(self.x) > self.lost_beyond
        return self._obs(), -err, False, done, {
            "success": bool(done and err < 0.05 and not self.lost),
            "success_possible": not self.lost}


def point_wrist(env: PointMass) -> np.ndarray:
    return np.array([env.x, 0.0, 0.0])
