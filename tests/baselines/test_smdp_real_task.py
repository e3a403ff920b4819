"""The semi-MDP bookkeeping of residual SAC on the real task (both engines): a transition that
spans k base steps (one gated step, then k − 1 gated-off ones) is stored with the discounted sum
of exactly those k rewards and the bootstrap discount γᵏ."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from resbench.baselines.priors.promp import ProMP, ProMPConfig
from resbench.baselines.residual.semi_mdp import ResidualEnv
from resbench.baselines.sac.algorithm import build_model
from resbench.baselines.sac.config import SacConfig
from resbench.baselines.sac.method import ResidualSacMethod, TrainCounters
from resbench.datasets import demos_for
from resbench.tasks.env import TaskEnv, make_task

from test_residual import StepsGate

GAMMA = 0.9
OPEN = (3, 4, 9, 15)          # decisions; k = 1, 5, 6, then 5 steps to the end (T = 20)


class RewardLog(gym.Wrapper):
    """Records every base reward the real env returns."""

    def __init__(self, env):
        super().__init__(env)
        self.rewards: list[float] = []

    def reset(self, **kw):
        self.rewards = []
        return self.env.reset(**kw)

    def step(self, action):
        out = self.env.step(action)
        self.rewards.append(float(out[1]))
        return out


@pytest.mark.parametrize("backend", ["pybullet", "sapien"])
def test_transitions_spanning_k_steps_carry_gamma_to_the_k(backend):
    overrides = {"episode_seconds": 2.0}
    spec, task = make_task("block-insertion-v1", overrides)
    T = task.max_episode_steps
    assert T == 20
    promp = ProMP.fit(list(demos_for(spec, task.config, 5, 0)), ProMPConfig(n_basis=8))
    # The gate is scripted (OPEN); learning_starts keeps SAC from updating in this short test.
    cfg = SacConfig(gamma=GAMMA, learning_starts=10_000, net_arch=(16, 16))
    method = ResidualSacMethod(cfg)
    model = build_model(method.config, 0)
    env = RewardLog(TaskEnv("block-insertion-v1", backend, overrides))
    try:
        renv = ResidualEnv(env, promp, StepsGate(OPEN), cfg.scale, T, reset_seeds=[7])
        counters = TrainCounters()
        method._train_episode(model, renv, np.random.default_rng(0), counters)
    finally:
        env.close()
    buf = model.replay_buffer
    n = buf.pos
    assert n == len(OPEN) == counters.decisions
    ends = [*OPEN[1:], T]
    ks = [b - a for a, b in zip(OPEN, ends)]
    assert ks == [1, 5, 6, 5]
    np.testing.assert_allclose(buf.discounts[:n, 0], [GAMMA ** k for k in ks], rtol=1e-6)
    r = env.rewards
    assert len(r) == T
    expected = [sum(GAMMA ** i * r[a + i] for i in range(k)) for a, k in zip(OPEN, ks)]
    np.testing.assert_allclose(buf.rewards[:n, 0], expected, rtol=1e-5)
    # Only the episode's last transition is terminal; the others bootstrap.
    np.testing.assert_array_equal(buf.dones[:n, 0], [0, 0, 0, 1])
    # The nominal steps before the first decision belong to no transition.
    assert counters.base_steps == T
