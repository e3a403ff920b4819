"""Behaviour cloning: a small MLP prior ``a = π(o)`` fitted to demonstration transitions.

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

The action output is unbounded (actions are joint or pose targets, not normalized commands);
``BcPolicy.act`` optionally clips it to ``[action_low, action_high]``.

Relative targets (``hold_index``): with joint position targets as actions and joint positions in
the observation, an absolute fit is dominated by "target ≈ current position" (the copycat
solution: it explains almost all of the action's variance and never moves the robot). Given
``hold_index`` (act_dim,), the observation entries that, taken as an action, hold the robot
still (−1: none for that action entry), the network fits ``a − o[hold_index]`` and ``act``
returns ``o[hold_index] + π(o)``.

Randomness comes from the ``rng`` argument only: the split draws from it directly, and two
``torch.Generator``s seeded from it (``int(rng.integers(2**31))``) initialise the weights and
shuffle the minibatches. On the CPU with one thread (``train_bc`` sets it) the same rng gives the
same weights bit for bit.

Checkpoints
-----------
After the epochs in ``checkpoint_epochs`` and after the last one, ``out_dir/epoch_<k>/`` receives
``policy.safetensors`` (the network's weights and the normalizer / clip buffers) and then
``policy.json`` (config, dims, epoch, dataset id, train/validation episode ids, SHA-256 of the
tensor file), both atomically, the JSON last, so a directory with a readable JSON holds a
complete checkpoint. ``load_bc`` reads only these two files: nothing is unpickled.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
import torch
from safetensors.torch import load as load_tensors
from safetensors.torch import save as save_tensors

from resbench.baselines.base import Policy
from resbench.core.atomic import atomic_write
from resbench.core.config import ConfigError, apply_overrides, to_dict

POLICY_CLASS = "bc"
"""``policy_class`` in a BC checkpoint's ``policy.json``."""
POLICY_TENSORS = "policy.safetensors"
POLICY_JSON = "policy.json"
_FORMAT = 1
_MIN_STD = 1e-6
"""A training-set σ below this marks a constant feature; its σ is set to 1 (centred only)."""

_ACTIVATIONS = {"elu": torch.nn.ELU, "relu": torch.nn.ReLU, "tanh": torch.nn.Tanh}


@dataclass(frozen=True)
class BcConfig:
    """Configuration of a behaviour-cloning prior. Unknown keys are an error."""

    hidden_sizes: tuple[int, ...] = (256, 256)
    """Widths of the MLP's hidden layers."""
    activation: Literal["elu", "relu", "tanh"] = "elu"
    """Nonlinearity after every hidden layer (none after the output layer)."""
    learning_rate: float = 1e-3
    """AdamW step size."""
    batch_size: int = 256
    """Transitions per gradient step (the last minibatch of an epoch may be smaller)."""
    epochs: int = 150
    """Passes over the training transitions."""
    weight_decay: float = 0.0
    """AdamW's decoupled weight decay (0: plain Adam)."""
    val_fraction: float = 0.1
    """Share of the episodes (of the transitions, without episode ids) held out for the
    validation MSE; 0 trains on everything and reports no validation MSE."""
    checkpoint_epochs: tuple[int, ...] = ()
    """Epochs (1-based, increasing) after which a checkpoint is written besides the final one."""
    normalize_obs: bool = True
    """Standardise observations with the training set's mean and std (stored in the policy)."""
    normalize_targets: bool = True
    """Fit the targets standardised per action entry (training set's mean and std, stored in
    the policy), so that every joint weighs the same in the loss (robomimic's action
    normalisation); otherwise the entries with the largest motions dominate it."""

    def __post_init__(self) -> None:
        if not self.hidden_sizes or any(isinstance(h, bool) or not isinstance(h, int) or h < 1
                                        for h in self.hidden_sizes):
            raise ValueError(f"hidden_sizes must be positive integers, got {self.hidden_sizes!r}")
        if self.activation not in _ACTIVATIONS:
            raise ValueError(f"activation must be one of {tuple(_ACTIVATIONS)}, got "
                             f"{self.activation!r}")
        if not (math.isfinite(self.learning_rate) and self.learning_rate > 0):
            raise ValueError(f"learning_rate must be > 0, got {self.learning_rate!r}")
        for name in ("batch_size", "epochs"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"{name} must be an integer ≥ 1, got {v!r}")
        if not (math.isfinite(self.weight_decay) and self.weight_decay >= 0):
            raise ValueError(f"weight_decay must be ≥ 0, got {self.weight_decay!r}")
        if not 0.0 <= self.val_fraction < 1.0:
            raise ValueError(f"val_fraction must be in [0, 1), got {self.val_fraction!r}")
        ce = self.checkpoint_epochs
        if any(isinstance(k, bool) or not isinstance(k, int) for k in ce) or \
                list(ce) != sorted(set(ce)) or (ce and not 1 <= ce[0] <= ce[-1] <= self.epochs):
            raise ValueError(f"checkpoint_epochs must be increasing integers in 1..{self.epochs}"
                             f" (epochs), got {ce!r}")


class BcPolicy(torch.nn.Module):
    """MLP ``π(o) = f((o − μ) / σ)`` with the normalizer and the action bounds as buffers."""

    def __init__(self, obs_dim: int, act_dim: int, config: BcConfig,
                 generator: torch.Generator | None = None):
        """Builds the network; with ``generator`` its weights are drawn from it (PyTorch's
        ``nn.Linear`` default: W, b ~ U(−1/√fan_in, 1/√fan_in)), otherwise left uninitialised
        (to be loaded). Normalizer: μ = 0, σ = 1; bounds: ±∞ (no clipping)."""
        super().__init__()
        self.config = config
        self.obs_dim, self.act_dim = int(obs_dim), int(act_dim)
        sizes = (self.obs_dim, *config.hidden_sizes, self.act_dim)
        layers: list[torch.nn.Module] = []
        for i, (n_in, n_out) in enumerate(zip(sizes[:-1], sizes[1:])):
            lin = torch.nn.utils.skip_init(torch.nn.Linear, n_in, n_out)
            if generator is not None:
                bound = 1.0 / math.sqrt(n_in)
                torch.nn.init.uniform_(lin.weight, -bound, bound, generator=generator)
                torch.nn.init.uniform_(lin.bias, -bound, bound, generator=generator)
            layers.append(lin)
            if i < len(sizes) - 2:
                layers.append(_ACTIVATIONS[config.activation]())
        self.net = torch.nn.Sequential(*layers)
        self.register_buffer("obs_mean", torch.zeros(self.obs_dim))
        self.register_buffer("obs_std", torch.ones(self.obs_dim))
        self.register_buffer("action_low", torch.full((self.act_dim,), -math.inf))
        self.register_buffer("action_high", torch.full((self.act_dim,), math.inf))
        self.register_buffer("hold_index", torch.full((self.act_dim,), -1, dtype=torch.int64))
        self.register_buffer("target_mean", torch.zeros(self.act_dim))
        self.register_buffer("target_std", torch.ones(self.act_dim))

    def set_hold_index(self, hold_index: np.ndarray | None) -> None:
        """Fit and act relative to ``obs[hold_index]`` (module docstring); None: absolute."""
        idx = np.full(self.act_dim, -1) if hold_index is None else np.asarray(hold_index)
        if idx.shape != (self.act_dim,) or np.any(idx < -1) or np.any(idx >= self.obs_dim) \
                or not np.issubdtype(idx.dtype, np.integer):
            raise ValueError(f"hold_index must be {self.act_dim} integers in [-1, "
                             f"{self.obs_dim}), got {hold_index!r}")
        self.hold_index.copy_(torch.as_tensor(idx, dtype=torch.int64))

    def hold(self, obs: torch.Tensor) -> torch.Tensor:
        """(B, act_dim) ``obs[:, hold_index]`` where ``hold_index >= 0``, else 0."""
        idx = self.hold_index
        gathered = obs[:, idx.clamp(min=0)]
        return torch.where(idx >= 0, gathered, torch.zeros_like(gathered))

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """(B, obs_dim) → (B, act_dim), unclipped: the target (the action, or its offset from
        ``hold(obs)`` with relative targets), de-standardised."""
        return self.normalized(obs) * self.target_std + self.target_mean

    def normalized(self, obs: torch.Tensor) -> torch.Tensor:
        """The network's raw output: the standardised target (what the loss compares)."""
        return self.net((obs - self.obs_mean) / self.obs_std)

    def set_action_bounds(self, low: np.ndarray | None, high: np.ndarray | None) -> None:
        """Clip ``act``'s output to [low, high] (each (act_dim,); None: unbounded that side)."""
        for name, v, fill in (("action_low", low, -math.inf), ("action_high", high, math.inf)):
            t = torch.full((self.act_dim,), fill) if v is None else \
                torch.as_tensor(np.asarray(v, dtype=np.float32))
            if t.shape != (self.act_dim,):
                raise ValueError(f"{name} must have shape ({self.act_dim},), got "
                                 f"{tuple(t.shape)}")
            getattr(self, name).copy_(t)
        if (self.action_low > self.action_high).any():
            raise ValueError("action_low exceeds action_high somewhere")

    @torch.no_grad()
    def act(self, obs: np.ndarray) -> np.ndarray:
        """Action(s) for ``obs`` of shape (obs_dim,) or (B, obs_dim): float32 (act_dim,) or
        (B, act_dim), clipped to the action bounds."""
        o = np.asarray(obs, dtype=np.float32)
        if o.ndim not in (1, 2) or o.shape[-1] != self.obs_dim:
            raise ValueError(f"obs must have shape ({self.obs_dim},) or (B, {self.obs_dim}), "
                             f"got {o.shape}")
        t = torch.from_numpy(np.ascontiguousarray(np.atleast_2d(o)))
        a = self(t) + self.hold(t)
        a = torch.clamp(a, self.action_low, self.action_high).numpy()
        return a[0] if o.ndim == 1 else a

    def as_policy(self) -> Policy:
        """The ``resbench.baselines.base.Policy`` ``(obs, step) -> action`` (stateless, marked
        so: ``evaluate_batched`` may interleave its episodes)."""
        return _StatelessPolicy(self)


class _StatelessPolicy:
    """``policy(obs, step) = bc.act(obs)``."""

    stateless = True

    def __init__(self, bc: BcPolicy):
        self.bc = bc

    def __call__(self, obs: np.ndarray, step: int) -> np.ndarray:
        return self.bc.act(obs)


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
        mean = o_tr.double().mean(0)
        std = o_tr.double().std(0, correction=0)
        std = torch.where(std < _MIN_STD, torch.ones_like(std), std)
        policy.obs_mean.copy_(mean.float())
        policy.obs_std.copy_(std.float())
    if cfg.normalize_targets:
        t_mean = a_tr.double().mean(0)
        t_std = a_tr.double().std(0, correction=0)
        t_std = torch.where(t_std < _MIN_STD, torch.ones_like(t_std), t_std)
        policy.target_mean.copy_(t_mean.float())
        policy.target_std.copy_(t_std.float())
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


def save_bc(directory: Path | str, policy: BcPolicy, epoch: int, dataset_id: str | None = None,
            episodes: dict | None = None) -> Path:
    """Write ``policy.safetensors`` then ``policy.json`` to ``directory`` (atomically, JSON last);
    returns ``directory``."""
    directory = Path(directory)
    tensors = {k: v.detach().clone().contiguous() for k, v in policy.state_dict().items()}
    blob = save_tensors(tensors)
    with atomic_write(directory / POLICY_TENSORS, "wb") as f:
        f.write(blob)
    meta = {"format": _FORMAT, "policy_class": POLICY_CLASS, "config": to_dict(policy.config),
            "obs_dim": policy.obs_dim, "act_dim": policy.act_dim, "epoch": int(epoch),
            "dataset_id": dataset_id, "episodes": episodes, "files": [POLICY_TENSORS],
            "tensors_sha256": hashlib.sha256(blob).hexdigest()}
    with atomic_write(directory / POLICY_JSON) as f:
        json.dump(meta, f, indent=1, sort_keys=True)
        f.write("\n")
    return directory


def bc_checkpoint_info(directory: Path | str) -> dict:
    """The validated ``policy.json`` of a BC checkpoint (config, dims, epoch, dataset id,
    episodes); ``ValueError`` naming the file if it is missing or not a BC checkpoint."""
    jpath = Path(directory) / POLICY_JSON
    try:
        meta = json.loads(jpath.read_text())
    except FileNotFoundError:
        raise ValueError(f"{jpath}: missing — {directory} is not a BC checkpoint (pass an "
                         f"epoch_<k> directory that train_bc wrote)") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise ValueError(f"{jpath}: unreadable ({e})") from None
    if not isinstance(meta, dict) or meta.get("policy_class") != POLICY_CLASS:
        raise ValueError(f"{jpath}: not a BC policy (policy_class "
                         f"{meta.get('policy_class') if isinstance(meta, dict) else None!r})")
    if meta.get("format") != _FORMAT:
        raise ValueError(f"{jpath}: format {meta.get('format')!r}, expected {_FORMAT}")
    for key in ("config", "obs_dim", "act_dim", "epoch", "tensors_sha256"):
        if key not in meta:
            raise ValueError(f"{jpath}: lacks {key!r}")
    return meta


def load_bc(directory: Path | str) -> BcPolicy:
    """The ``BcPolicy`` saved in ``directory`` (eval mode). Reads only ``policy.json`` and
    ``policy.safetensors``; ``ValueError`` if either is missing, damaged or inconsistent."""
    directory = Path(directory)
    meta = bc_checkpoint_info(directory)
    tpath = directory / POLICY_TENSORS
    try:
        blob = tpath.read_bytes()
    except FileNotFoundError:
        raise ValueError(f"{tpath}: missing, though {POLICY_JSON} names it") from None
    if hashlib.sha256(blob).hexdigest() != meta["tensors_sha256"]:
        raise ValueError(f"{tpath} does not match {POLICY_JSON} (edited or from another "
                         f"checkpoint)")
    try:
        cfg = apply_overrides(BcConfig(), meta["config"], f"{directory / POLICY_JSON} config")
    except ConfigError as e:
        raise ValueError(str(e)) from None
    try:
        tensors = load_tensors(blob)
    except Exception as e:  # safetensors raises its own error types
        raise ValueError(f"{tpath}: unreadable safetensors ({type(e).__name__}: {e})") from None
    policy = BcPolicy(meta["obs_dim"], meta["act_dim"], cfg)
    try:
        policy.load_state_dict(tensors, strict=True)
    except RuntimeError as e:
        raise ValueError(f"{tpath}: the tensors do not fit the network of {POLICY_JSON} "
                         f"({e})") from None
    return policy.eval()
