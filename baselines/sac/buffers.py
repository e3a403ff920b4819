"""The replay buffer of residual SAC's semi-MDP: SB3's ``ReplayBuffer`` plus a per-transition
discount γᵏ, and the n-step transitions across gated decisions that go into it."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.type_aliases import ReplayBufferSamples


def n_step_transitions(pending: list, next_obs: np.ndarray, done: bool, n: int) -> list:
    """The transitions ready to store after a decision, taken off ``pending`` (its
    ``(obs, u, R, d)`` entries, oldest first, the newest just appended with ``d = γᵏ``):
    ``(obs, u, return, next_obs, done, discount)`` with the n-step return
    ``Σ_j (Π_{i<j} d_i) R_j`` and discount ``Π d_i`` over the entries it spans. The oldest is
    ready once ``n`` entries wait; at ``done`` every entry is, each spanning to the end."""
    out = []
    while pending and (len(pending) >= n or done):
        ret, disc = 0.0, 1.0
        for _, _, r, d in pending[:n]:
            ret += disc * r
            disc *= d
        obs, u = pending[0][0], pending[0][1]
        out.append((obs, u, ret, next_obs, done and len(pending) <= n, disc))
        pending.pop(0)
        if not done:
            break
    return out


class SmdpReplayBuffer(ReplayBuffer):
    """SB3's replay buffer plus a per-transition bootstrap discount γᵏ (``infos[i]["discount"]``,
    required), returned as ``ReplayBufferSamples.discounts`` which ``SAC.train`` uses in place of
    γ."""

    def __init__(self, buffer_size: int, observation_space: gym.spaces.Space,
                 action_space: gym.spaces.Space, device: torch.device | str = "auto",
                 n_envs: int = 1, optimize_memory_usage: bool = False,
                 handle_timeout_termination: bool = True):
        if optimize_memory_usage:
            raise ValueError("SmdpReplayBuffer does not support optimize_memory_usage")
        super().__init__(buffer_size, observation_space, action_space, device, n_envs=n_envs,
                         optimize_memory_usage=False,
                         handle_timeout_termination=handle_timeout_termination)
        self.discounts = np.zeros((self.buffer_size, self.n_envs), dtype=np.float32)

    def add(self, obs, next_obs, action, reward, done, infos) -> None:
        self.discounts[self.pos] = np.array([info["discount"] for info in infos])
        super().add(obs, next_obs, action, reward, done, infos)

    def _get_samples(self, batch_inds: np.ndarray, env=None) -> ReplayBufferSamples:
        # n_envs == 1 here (asserted in build_model), so the env index is 0.
        samples = super()._get_samples(batch_inds, env)
        disc = self.discounts[batch_inds, 0].reshape(-1, 1)
        return samples._replace(discounts=self.to_torch(disc))

    ARRAYS = ("observations", "next_observations", "actions", "rewards", "dones", "timeouts",
              "discounts")
    """The arrays a checkpoint stores."""
