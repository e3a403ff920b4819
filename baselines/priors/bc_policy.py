"""The behaviour-cloning policy: a small MLP prior ``a = π(o)`` with its normalizers and bounds.

``BcPolicy`` computes π(o) = σ_a f((o − μ) / σ) + μ_a: an MLP ``f`` (``BcConfig``'s hidden
layers and activation) between the observation's normalizer (μ, σ) and the target's (μ_a, σ_a),
all buffers of the module, so a saved policy carries them (``resbench.baselines.priors.
bc_training`` fits them, ``bc_checkpoint`` saves and loads them).

The action output is unbounded (actions are joint or pose targets, not normalized commands);
``BcPolicy.act`` optionally clips it to ``[action_low, action_high]``.

Relative targets (``hold_index``): with joint position targets as actions and joint positions in
the observation, an absolute fit is dominated by "target ≈ current position" (the copycat
solution: it explains almost all of the action's variance and never moves the robot). Given
``hold_index`` (act_dim,), the observation entries that, taken as an action, hold the robot
still (−1: none for that action entry), the network fits ``a − o[hold_index]`` and ``act``
returns ``o[hold_index] + π(o)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
import torch

from resbench.baselines.base import Policy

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
