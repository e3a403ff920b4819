"""Uncertainty of an imitation prior at a state, and the two ways the residual uses it.

σ(s): distance to the prior's data
-----------------------------------
The prior π_IL was fitted to demonstrations; where the robot is far from every demonstrated
state, the prior is extrapolating. With the wrist position p(s) (world frame, m) and the wrist
positions {p_j} of the prior's training demonstrations (every recorded step of every training
episode, ``Dataset.wrist_points``)::

    σ(s) = min_j ‖p(s) − p_j‖₂                       (metres; nearest neighbour, KD-tree)

``DemoUncertainty`` answers this with ``scipy.spatial.cKDTree`` (exact nearest neighbour,
O(log M) per query after an O(M log M) build).

Uses in residual PPO (``resbench.baselines.ppo``)
--------------------------------------------------
With the residual's mean in action units m_θ(s) = c ⊙ tanh(μ_θ(s)) (c the per-component scale):

- loss (``uncertainty-loss-ppo``), added to the PPO loss of a minibatch of B states::

      L_σ = −λ · (1/B) Σ_b σ(s_b) · ‖m_θ(s_b)‖₂        (``uncertainty_loss``, λ ≥ 0)

  so minimising the loss pushes the residual's mean to be large where the prior is uncertain
  (bounded by the tanh: ‖m‖ ≤ ‖c‖). Its gradient in m is −λ σ_b m_b / (B ‖m_b‖) (0 at m_b = 0,
  PyTorch's subgradient of the norm).

- reward (``uncertainty-reward-ppo``), per step with the executed residual a_res,t::

      r'_t = r_t + α · σ(s_t) · ‖a_res,t‖₂               (``uncertainty_bonus``, α ≥ 0)

Units: σ in m, residuals in the action's units, so λ and α are per (m · action unit).
"""

from __future__ import annotations

import numpy as np
import torch
from scipy.spatial import cKDTree


class DemoUncertainty:
    """σ(p) = min_j ‖p − p_j‖ over demonstration points ``points`` (M, 3) (module docstring)."""

    def __init__(self, points: np.ndarray):
        pts = np.asarray(points, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) == 0:
            raise ValueError(f"points must be (M, 3) with M >= 1 wrist positions, got "
                             f"{pts.shape}")
        if not np.isfinite(pts).all():
            raise ValueError("points hold non-finite values")
        self.n_points = len(pts)
        self._tree = cKDTree(pts)

    def __call__(self, p: np.ndarray) -> np.ndarray:
        """σ at positions ``p`` (N, 3) (or (3,)): (N,) float64 (or a float), metres."""
        q = np.asarray(p, dtype=np.float64)
        d, _ = self._tree.query(np.atleast_2d(q), k=1)
        return float(d[0]) if q.ndim == 1 else d

    @classmethod
    def from_dataset(cls, dataset, episode_ids) -> "DemoUncertainty":
        """From every wrist position of episodes ``episode_ids`` of a
        ``resbench.tasks.demos.dataset.Dataset``."""
        return cls(dataset.wrist_points(list(episode_ids)))


def uncertainty_loss(sigma: torch.Tensor, residual_mean: torch.Tensor) -> torch.Tensor:
    """−(1/B) Σ_b σ_b ‖m_b‖₂ for σ (B,) or (B, 1) and residual means m (B, A): the loss term
    without its λ (module docstring)."""
    s = sigma.reshape(-1)
    if s.shape[0] != residual_mean.shape[0]:
        raise ValueError(f"sigma has {s.shape[0]} entries, residual_mean {residual_mean.shape[0]} "
                         f"rows")
    return -(s * torch.linalg.vector_norm(residual_mean, dim=-1)).mean()


def uncertainty_bonus(sigma: np.ndarray, residual: np.ndarray) -> np.ndarray:
    """σ_i ‖a_res,i‖₂ for σ (N,) and executed residuals (N, A): the reward term without α."""
    return np.asarray(sigma, dtype=np.float64) * np.linalg.norm(residual, axis=-1)
