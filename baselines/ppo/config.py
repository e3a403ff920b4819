"""Configuration of residual PPO (the ``residual-ppo``, ``uncertainty-loss-ppo`` and
``uncertainty-reward-ppo`` methods): ``ResidualPpoConfig``.

Every field has a docstring (``benchmark info residual-ppo`` lists them with their effective
defaults); unknown keys and out-of-range values are an error.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from resbench.baselines.priors.bc_method import DART_PRIOR, BcMethodConfig


@dataclass(frozen=True)
class ResidualPpoConfig:
    """Configuration of residual PPO (the three ``*-ppo`` methods). Unknown keys are an error."""

    prior: BcMethodConfig = field(
        default_factory=lambda: BcMethodConfig(**DART_PRIOR))
    """The BC prior: teacher data, subset and fit, as the ``bc`` method's config; by default
    the ``bc-dart`` prior (``DART_PRIOR``: a prior trained on noise-free demonstrations
    succeeded on 0 % of trigger-lever's held-out episodes, the DART prior on 46 %)."""
    residual_scale: tuple[float, ...] = (0.02, 0.02, 0.02, 0.1, 0.1, 0.1, 0.15)
    """c: the largest residual per action component, action units (a_res = c ⊙ tanh(u)). The
    values are for the first components; the last value also covers every further one. The
    default is the hand tasks' layout: wrist x, y, z 2 cm, roll, pitch, yaw 0.1 rad, finger
    joints 0.15 rad."""
    init_mean_scale: float = 0.01
    """Factor on the actor's last-layer weights (bias zeroed): initial residual mean ≈ 0."""
    init_std: float = 0.1
    """Initial std of u (before the tanh): exploration ≈ ±0.1 c at u = 0 (2 mm on the wrist).
    The hand tasks' priors tolerate little noise: on trigger-lever (SAPIEN, seed 0, 30k steps,
    bc-dart prior at 46 %) std 0.5 makes every training episode fail and PPO unlearns the prior
    (curve 60 % → 0 %, held-out 0 %); std 0.1 keeps it (held-out 48 %)."""
    residual_warmup_steps: int = 0
    """A guard that keeps the prior: over the first N env steps the residual's scale ramps
    linearly from 0 to c (at PPO iteration k, c · min(1, k · steps_per_iteration / N)), in the
    training envs, the curve and checkpoint evaluations and the saved checkpoints alike, so the
    early rollouts stay near the prior's successes while the critic learns their value. It is
    Policy Decorator's progressive exploration schedule (Yuan et al. 2024, "Policy Decorator:
    Model-Agnostic Online Refinement for Large Policy Model", ICLR 2025) made on-policy: that
    schedule executes the residual with a probability rising to 1, which suits an off-policy
    learner but would make PPO's stored actions differ from those executed; a ramped scale
    keeps every executed action a function of the sampled one. 0 (the default): off, the
    study's published setting. With ``init_std`` and ``init_mean_scale`` (ResiP's small
    initial residual and exploration, Ankile et al. 2024, "From Imitation to Refinement") and
    ``residual_scale`` (both papers' bounded residual) it makes the ``guarded`` settings."""
    uncertainty_loss_coef: float = 0.0
    """λ ≥ 0 of −λ E[σ(s) ‖c ⊙ tanh(μ_θ(s))‖] in the PPO loss (``uncertainty-loss-ppo``)."""
    uncertainty_reward_coef: float = 0.0
    """α ≥ 0 of the reward term α σ(s) ‖a_res‖ (``uncertainty-reward-ppo``)."""
    workers: int = 2
    """Worker processes simulating the envs (0: all in the training process)."""
    envs_per_worker: int = 8
    """Envs per worker process (with ``workers = 0``: envs in the training process)."""
    num_steps_per_env: int = 32
    """Steps per env per PPO iteration (rollout length)."""
    num_learning_epochs: int = 5
    """PPO epochs over each rollout."""
    num_mini_batches: int = 4
    """Minibatches per epoch."""
    learning_rate: float = 1e-3
    """Adam step size (initial value: the adaptive schedule adjusts it to ``desired_kl``)."""
    desired_kl: float = 0.01
    """Target KL of rsl_rl's adaptive learning-rate schedule."""
    critic_learning_rate: float = 0.0
    """The critic's own fixed Adam step size; 0 (the default): rsl_rl's one step size for
    actor and critic. With the small exploration std the hand priors need, KL(old ‖ new)
    exceeds 2 × ``desired_kl`` even at the schedule's floor of 1e-5 (write-on-paper and
    trigger-lever, SAPIEN: 0.02–0.07 per minibatch at 1e-5), so the shared step size sits at
    1e-5 from the first update on, for the critic too."""
    clipped_value_loss: bool = True
    """rsl_rl's clipped value loss (the value may move ±``clip_param`` per update where that
    helps the loss; in return units)."""
    clip_param: float = 0.2
    """PPO ratio clip ε."""
    gamma: float = 0.99
    """Discount per policy step."""
    lam: float = 0.95
    """GAE λ."""
    entropy_coef: float = 0.0
    """Entropy bonus coefficient."""
    value_loss_coef: float = 1.0
    """Value loss coefficient."""
    max_grad_norm: float = 1.0
    """Gradient norm clip of actor and critic."""
    hidden_dims: tuple[int, ...] = (256, 256, 128)
    """Hidden layers of the actor and of the critic (rsl_rl ``MLPModel``s)."""
    activation: Literal["elu", "relu", "tanh"] = "elu"
    """Hidden-layer nonlinearity."""
    obs_normalization: bool = True
    """Empirical observation normalization in actor and critic (rsl_rl's)."""
    bootstrap_time_outs: bool = False
    """Bootstrap at the episode's time limit (rsl_rl's ``time_outs``). Off: the suite's tasks
    observe their phase t / T, so the horizon is part of the state and its end a true terminal
    (as in residual SAC)."""
    end_lost_episodes: bool = True
    """End a training episode at the step where the task reports that it can no longer
    succeed (``info["success_possible"]`` False: a per-step tracking bound of its success
    condition broke), as a true terminal (no bootstrap): the early termination of
    motion-tracking RL (DeepMimic, Peng et al. 2018; ManipTrans). The hand tasks' dense
    rewards keep paying past a broken bound, so without it PPO raises the return and not the
    success. With it, on write-on-paper (SAPIEN, seeds 100–102, not a study's, 50k steps), the
    training success rises from 31.6 to 40.7 % and from 22.9 to 33.3 % where the prior succeeds
    at times (5.1 → 4.5 % from seed 102's nearly useless prior; ``results/README.md``). Tasks
    without ``success_possible`` are unaffected; evaluation always runs whole episodes."""
    success_bonus: float = 0.0
    """Reward added at the step that ends a successful training episode (the task's
    ``info["success"]``), in the task reward's units; 0 (the default): the task's reward alone.
    Off because 50 (about half an episode's return) on top of ``end_lost_episodes`` lowers the
    training success on write-on-paper seeds 100 and 101 (40.7 → 30.4 %, 33.3 → 30.0 %)."""
    max_curve_points: int = 20
    """At most this many curve points below the budget (module docstring)."""
    score_checkpoints: int = 3
    """Checkpoints averaged in ``score_last_checkpoints``."""
    checkpoint_interval_steps: int = 20_000
    """Env steps between those checkpoints."""

    def __post_init__(self) -> None:
        if not self.residual_scale or any(not (math.isfinite(s) and s > 0)
                                          for s in self.residual_scale):
            raise ValueError(f"residual_scale must list positive numbers, got "
                             f"{self.residual_scale!r}")
        if not (isinstance(self.critic_learning_rate, (int, float))
                and math.isfinite(self.critic_learning_rate) and self.critic_learning_rate >= 0):
            raise ValueError(f"critic_learning_rate must be > 0, or 0 for the actor's step "
                             f"size, got {self.critic_learning_rate!r}")
        for name in ("init_std", "learning_rate", "clip_param", "desired_kl", "max_grad_norm"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)!r}")
        for name in ("init_mean_scale", "uncertainty_loss_coef", "uncertainty_reward_coef",
                     "success_bonus", "entropy_coef", "value_loss_coef"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)!r}")
        if isinstance(self.residual_warmup_steps, bool) or \
                not isinstance(self.residual_warmup_steps, int) or self.residual_warmup_steps < 0:
            raise ValueError(f"residual_warmup_steps must be an integer >= 0 (env steps; 0: "
                             f"off), got {self.residual_warmup_steps!r}")
        for name in ("envs_per_worker", "num_steps_per_env", "num_learning_epochs",
                     "num_mini_batches", "max_curve_points", "score_checkpoints",
                     "checkpoint_interval_steps"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"{name} must be an integer >= 1, got {v!r}")
        if isinstance(self.workers, bool) or not isinstance(self.workers, int) \
                or self.workers < 0:
            raise ValueError(f"workers must be an integer >= 0, got {self.workers!r}")
        if not (0 <= self.gamma <= 1 and 0 <= self.lam <= 1):
            raise ValueError(f"gamma and lam must be in [0, 1], got {self.gamma}, {self.lam}")
        if not self.hidden_dims or any(h < 1 for h in self.hidden_dims):
            raise ValueError(f"hidden_dims must be positive, got {self.hidden_dims!r}")

    def residual_gain(self, iteration: int, steps_per_iteration: int) -> float:
        """The factor on c at PPO iteration ``iteration`` (``residual_warmup_steps``)."""
        if self.residual_warmup_steps == 0:
            return 1.0
        return min(1.0, iteration * steps_per_iteration / self.residual_warmup_steps)

    @property
    def num_envs(self) -> int:
        return max(self.workers, 1) * self.envs_per_worker

    def scale_vector(self, act_dim: int) -> np.ndarray:
        """c (act_dim,): ``residual_scale`` with its last value repeated."""
        s = list(self.residual_scale)[:act_dim]
        return np.asarray(s + [s[-1]] * (act_dim - len(s)), dtype=np.float32)
