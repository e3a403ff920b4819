"""BC prior + bounded residual: the residual's vectorized MDP and the composed policy.

    a = clip(π_IL(s) + c ⊙ tanh(u), low, high)

π_IL is a frozen prior (``BcPolicy.act``, batched), u the residual learner's action (rsl_rl's
Gaussian sample while training, its mean μ_θ(s) when deployed), c the per-component residual
scale in action units, [low, high] the action space's finite bounds. ``ResidualVecEnv`` is the
rsl_rl ``VecEnv`` the learner trains in (see ``resbench.baselines.ppo``);
``ResidualPolicy`` the deterministic ``Policy`` the protocol scores.
"""

from __future__ import annotations

from typing import Callable

import numpy as np
import torch
from rsl_rl.env import VecEnv
from rsl_rl.models import MLPModel
from tensordict import TensorDict

from resbench.baselines.envs.rsl_vec_env import TaskVecEnv
from resbench.baselines.priors.bc_policy import BcPolicy
from resbench.baselines.residual.uncertainty import DemoUncertainty, uncertainty_bonus


class ResidualVecEnv(VecEnv):
    """The residual's MDP over a ``TaskVecEnv``: rsl_rl's action u becomes
    a = clip(π_IL(o) + c ⊙ tanh(u)); the reward gets α σ(s) ‖a_res‖ (α = ``reward_coef``);
    the step that ends a successful episode gets ``success_bonus`` more;
    observations get the groups ``"sigma"`` (N, 1): σ(s) of ``sigma`` at the wrist, and
    ``"prior_action"`` (N, A): π_IL(o) (neither is an input of the networks); without
    ``bootstrap_time_outs`` the ``time_outs`` are dropped (the horizon is a true terminal)."""

    def __init__(self, inner: TaskVecEnv, prior: Callable[[np.ndarray], np.ndarray],
                 scale: np.ndarray, sigma: DemoUncertainty, action_low: np.ndarray | None,
                 action_high: np.ndarray | None, reward_coef: float = 0.0,
                 bootstrap_time_outs: bool = False, success_bonus: float = 0.0):
        self.inner = inner
        self.prior = prior
        """``prior(obs (N, obs_dim)) -> (N, A)``: π_IL."""
        self.scale = np.asarray(scale, dtype=np.float32)
        self.sigma = sigma
        self.low, self.high = action_low, action_high
        self.reward_coef = float(reward_coef)
        self.bootstrap_time_outs = bootstrap_time_outs
        self.success_bonus = float(success_bonus)
        self.num_envs, self.num_actions = inner.num_envs, inner.num_actions
        self.max_episode_length, self.device = inner.max_episode_length, inner.device
        self.cfg = {**inner.cfg, "residual_scale": self.scale.tolist(),
                    "uncertainty_reward_coef": self.reward_coef}
        self.bonus_sum = 0.0
        """Σ over steps and envs of the reward term α σ ‖a_res‖ (diagnostic)."""
        self.clip_counts: dict | None = {"env_steps": 0, "clipped_steps": 0,
                                         "bonus_unclipped_sum": 0.0}
        """Diagnostics of the action's clip: env steps taken, those where the clip cut the
        residual (some component of prior + residual past a bound), and Σ α σ ‖·‖ of the residual
        before the clip (the bonus as it was paid before the fix that pays it on the executed
        residual); None after resuming a run whose saved state predates these counts."""
        self._obs = self._augment(inner.get_observations())

    @property
    def episode_length_buf(self) -> torch.Tensor:
        return self.inner.episode_length_buf

    @episode_length_buf.setter
    def episode_length_buf(self, value: torch.Tensor) -> None:
        self.inner.episode_length_buf = value

    def _augment(self, obs: TensorDict) -> TensorDict:
        obs = obs.clone(False)
        obs["sigma"] = torch.from_numpy(self.sigma(obs["wrist"].numpy())
                                        .astype(np.float32)[:, None])
        obs["prior_action"] = torch.from_numpy(np.asarray(self.prior(obs["policy"].numpy()),
                                                          dtype=np.float32))
        return obs

    def get_observations(self) -> TensorDict:
        return self._obs

    def resync(self) -> TensorDict:
        """Recompute the observations from the inner env's (after ``inner.restore``)."""
        self._obs = self._augment(self.inner.get_observations())
        return self._obs

    def step(self, actions: torch.Tensor):
        u = actions.detach().cpu().numpy()
        residual = self.scale * np.tanh(u)
        prior = self._obs["prior_action"].numpy()
        a = prior + residual
        executed = residual
        if self.low is not None or self.high is not None:
            a = np.clip(a, self.low, self.high)
            # the residual the clipped action carries out: where prior + residual passes a
            # bound, only the part up to it (the rest moves nothing, so it earns no bonus)
            executed = np.clip(residual, None if self.low is None else self.low - prior,
                               None if self.high is None else self.high - prior)
        sigma = self._obs["sigma"].numpy()[:, 0]
        obs, rewards, dones, extras = self.inner.step(torch.from_numpy(a.astype(np.float32)))
        if self.reward_coef:
            bonus = self.reward_coef * uncertainty_bonus(sigma, executed)
            rewards = rewards + torch.from_numpy(bonus.astype(np.float32))
            self.bonus_sum += float(bonus.sum())
        if self.clip_counts is not None:
            self.clip_counts["env_steps"] += len(u)
            self.clip_counts["clipped_steps"] += int((executed != residual).any(axis=1).sum())
            if self.reward_coef:
                self.clip_counts["bonus_unclipped_sum"] += float(
                    (self.reward_coef * uncertainty_bonus(sigma, residual)).sum())
        if self.success_bonus:
            rewards = rewards + self.success_bonus * extras["successes"].to(rewards.dtype)
        if not self.bootstrap_time_outs:
            extras = {k: v for k, v in extras.items() if k != "time_outs"}
        self._obs = self._augment(obs)
        return self._obs, rewards, dones, extras

    def close(self) -> None:
        self.inner.close()


def action_bounds(space) -> tuple[np.ndarray | None, np.ndarray | None]:
    """The finite (low, high) of a Box (None for a side that is unbounded everywhere)."""
    low, high = np.asarray(space.low, np.float32), np.asarray(space.high, np.float32)
    return (low if np.isfinite(low).any() else None), (high if np.isfinite(high).any() else None)


class ResidualPolicy:
    """The deterministic composed policy a = clip(π_IL(o) + c ⊙ tanh(μ_θ(o))) for one env."""

    stateless = True
    """Its action depends on the observation alone (``resbench.baselines.base.evaluate_batched``
    may interleave its episodes)."""

    def __init__(self, prior: BcPolicy, actor: MLPModel, scale: np.ndarray,
                 low: np.ndarray | None, high: np.ndarray | None):
        self.prior, self.actor, self.scale, self.low, self.high = prior, actor, scale, low, high

    @torch.no_grad()
    def __call__(self, obs: np.ndarray, step: int) -> np.ndarray:
        o = np.asarray(obs, dtype=np.float32)[None]
        self.actor.eval()
        mu = self.actor(TensorDict({"policy": torch.from_numpy(o)}, batch_size=[1]))[0].numpy()
        a = self.prior.act(o)[0] + self.scale * np.tanh(mu)
        return np.clip(a, self.low, self.high) if self.low is not None or \
            self.high is not None else a
