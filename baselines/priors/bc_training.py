"""Behaviour cloning's fit: ``train_bc`` fits a ``BcPolicy`` to demonstration transitions.

Training (``train_bc``)
-----------------------
Given transitions (o_i, a_i), i < N, of a demonstration dataset (``resbench.tasks.demos.dataset``,
``Dataset.transitions``):

1. split: with per-transition episode ids, a ``val_fraction`` of the *episodes* (at least one)
   is held out, so no validation transition comes from an episode seen in training; without
   them, a ``val_fraction`` of the transitions;
2. normalize: μ, σ of the training observations (σ = 1 where a feature is constant,
   σ < 1e-6); the network sees (o − μ) / σ; μ, σ are buffers of the policy and are saved with it;
3. fit: minimise the mean squared error  L = 1/(B·A) Σ_b ‖π̃(o_b) − ã_b‖²  (ã: the target
   standardised per action entry with the training set's μ_a, σ_a, also buffers, when
   ``normalize_targets``; π = σ_a π̃ + μ_a)  over minibatches of
   ``batch_size`` (a fresh permutation every epoch) with AdamW (decoupled weight decay
   ``weight_decay``; 0 gives Adam) for ``epochs`` epochs.

With ``hold_index`` the targets are the actions' offsets from the holding action
(``resbench.baselines.priors.bc_policy``, "Relative targets").

Randomness comes from the ``rng`` argument only: the split draws from it directly, and two
``torch.Generator``s seeded from it (``int(rng.integers(2**31))``) initialise the weights and
shuffle the minibatches. On the CPU with one thread (``train_bc`` sets it) the same rng gives the
same weights bit for bit.

After the epochs in ``checkpoint_epochs`` and after the last one, with an ``out_dir``, the
policy is saved to ``out_dir/epoch_<k>/`` (``resbench.baselines.priors.bc_checkpoint``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from resbench.baselines.priors.bc_checkpoint import save_bc
from resbench.baselines.priors.bc_policy import BcConfig, BcPolicy

_MIN_STD = 1e-6
"""A training-set σ below this marks a constant feature; its σ is set to 1 (centred only)."""


@dataclass
class BcResult:
    """What ``train_bc`` returns."""

    policy: BcPolicy
    """The network after the last epoch (eval mode)."""
    train_mse: list[float]
    """Per epoch: the mean of the minibatch losses (MSE per action component, of the
    standardised targets when ``normalize_targets``)."""
    val_mse: list[float]
    """Per epoch, after it: the MSE on the held-out transitions, in the same units as
    ``train_mse`` (empty if val_fraction is 0)."""
    train_episodes: list[int] | None
    """Episode ids trained on (None without episode ids)."""
    val_episodes: list[int] | None
    """Episode ids held out (None without episode ids)."""
    checkpoints: dict[int, Path] = field(default_factory=dict)
    """Epoch → checkpoint directory written (empty without ``out_dir``)."""


def _moments(x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Per-column mean and population std of ``x`` in float64, returned as float32; a std
    below ``_MIN_STD`` (a constant column) is read as 1."""
    mean = x.double().mean(0)
    std = x.double().std(0, correction=0)
    std = torch.where(std < _MIN_STD, torch.ones_like(std), std)
    return mean.float(), std.float()


def _split(n: int, episode_ids: np.ndarray | None, fraction: float, rng: np.random.Generator
           ) -> tuple[np.ndarray, np.ndarray, list[int] | None, list[int] | None]:
    """(train rows, val rows, train episodes, val episodes) — step 1 of the module docstring."""
    if episode_ids is None:
        if fraction == 0:
            return np.arange(n), np.arange(0), None, None
        n_val = max(1, int(round(fraction * n)))
        if n_val >= n:
            raise ValueError(f"{n} transitions are too few for val_fraction {fraction}")
        perm = rng.permutation(n)
        return np.sort(perm[n_val:]), np.sort(perm[:n_val]), None, None
    episodes = np.unique(episode_ids)
    if fraction == 0:
        return np.arange(n), np.arange(0), episodes.tolist(), []
    n_val = max(1, int(round(fraction * len(episodes))))
    if n_val >= len(episodes):
        raise ValueError(f"{len(episodes)} episode(s) are too few to hold out a val_fraction of "
                         f"{fraction}; give more episodes or set val_fraction=0")
    perm = rng.permutation(episodes)
    val_eps = np.sort(perm[:n_val])
    is_val = np.isin(episode_ids, val_eps)
    return (np.flatnonzero(~is_val), np.flatnonzero(is_val),
            np.sort(perm[n_val:]).tolist(), val_eps.tolist())


def _check_inputs(obs, actions, episode_ids) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    obs = np.asarray(obs, dtype=np.float32)
    actions = np.asarray(actions, dtype=np.float32)
    if obs.ndim != 2 or actions.ndim != 2 or len(obs) != len(actions) or len(obs) == 0:
        raise ValueError(f"obs and actions must be (N, obs_dim) and (N, act_dim) with the same "
                         f"N ≥ 1, got {obs.shape} and {actions.shape}")
    if not (np.isfinite(obs).all() and np.isfinite(actions).all()):
        raise ValueError("obs or actions hold non-finite values")
    if episode_ids is not None:
        episode_ids = np.asarray(episode_ids)
        if episode_ids.shape != (len(obs),) or not np.issubdtype(episode_ids.dtype, np.integer):
            raise ValueError(f"episode_ids must be ({len(obs)},) integers (one per transition), "
                             f"got {episode_ids.shape} {episode_ids.dtype}")
    return obs, actions, episode_ids


def train_bc(obs: np.ndarray, actions: np.ndarray, cfg: BcConfig, rng: np.random.Generator,
             out_dir: Path | str | None = None, episode_ids: np.ndarray | None = None,
             dataset_id: str | None = None, action_low: np.ndarray | None = None,
             action_high: np.ndarray | None = None,
             hold_index: np.ndarray | None = None) -> BcResult:
    """Fit a ``BcPolicy`` to (N, obs_dim) ``obs`` → (N, act_dim) ``actions`` (module docstring).

    ``episode_ids`` (N,): the episode of each transition (``Dataset.transition_episode_ids``),
    for the split by episode; ``dataset_id`` is recorded in the checkpoints; ``action_low`` /
    ``action_high`` bound ``act``'s output; ``hold_index`` makes the targets relative (module
    docstring). Checkpoints go to ``out_dir/epoch_<k>/`` when ``out_dir`` is given."""
    torch.set_num_threads(1)
    obs, actions, episode_ids = _check_inputs(obs, actions, episode_ids)
    train_rows, val_rows, train_eps, val_eps = _split(len(obs), episode_ids, cfg.val_fraction,
                                                      rng)
    init_gen = torch.Generator().manual_seed(int(rng.integers(2**31)))
    shuffle_gen = torch.Generator().manual_seed(int(rng.integers(2**31)))
    policy = BcPolicy(obs.shape[1], actions.shape[1], cfg, generator=init_gen)
    policy.set_action_bounds(action_low, action_high)
    policy.set_hold_index(hold_index)
    targets = (torch.from_numpy(actions) - policy.hold(torch.from_numpy(obs))).numpy()
    o_tr, a_tr = torch.from_numpy(obs[train_rows]), torch.from_numpy(targets[train_rows])
    o_va, a_va = torch.from_numpy(obs[val_rows]), torch.from_numpy(targets[val_rows])
    if cfg.normalize_obs:
        mean, std = _moments(o_tr)
        policy.obs_mean.copy_(mean)
        policy.obs_std.copy_(std)
    if cfg.normalize_targets:
        t_mean, t_std = _moments(a_tr)
        policy.target_mean.copy_(t_mean)
        policy.target_std.copy_(t_std)
    mu_t, sd_t = policy.target_mean, policy.target_std
    a_tr, a_va = (a_tr - mu_t) / sd_t, (a_va - mu_t) / sd_t
    opt = torch.optim.AdamW(policy.parameters(), lr=cfg.learning_rate,
                            weight_decay=cfg.weight_decay)
    ident = {"dataset_id": dataset_id, "episodes": None if train_eps is None else
             {"train": train_eps, "val": val_eps}}
    result = BcResult(policy=policy, train_mse=[], val_mse=[], train_episodes=train_eps,
                      val_episodes=val_eps)
    save_at = set(cfg.checkpoint_epochs) | {cfg.epochs}
    n = len(o_tr)
    for epoch in range(1, cfg.epochs + 1):
        policy.train()
        perm = torch.randperm(n, generator=shuffle_gen)
        total = 0.0
        for start in range(0, n, cfg.batch_size):
            idx = perm[start:start + cfg.batch_size]
            loss = torch.nn.functional.mse_loss(policy.normalized(o_tr[idx]), a_tr[idx])
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            total += float(loss.detach()) * len(idx)
        result.train_mse.append(total / n)
        policy.eval()
        if len(o_va):
            with torch.no_grad():
                result.val_mse.append(float(torch.nn.functional.mse_loss(
                    policy.normalized(o_va), a_va)))
        if out_dir is not None and epoch in save_at:
            result.checkpoints[epoch] = save_bc(Path(out_dir) / f"epoch_{epoch}", policy,
                                                epoch=epoch, **ident)
    policy.eval()
    return result
