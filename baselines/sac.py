"""Residual SAC: stable-baselines3's SAC learning the residual of ``resbench.baselines.residual``.

The methods ``residual-always``, ``residual-distance-gate`` and ``residual-variance-gate`` are this
class with a different gate. The SAC update is SB3's (``SAC.train``); this module only drives it:

Training loop (one place, ``ResidualSacMethod._train_episode``)
---------------------------------------------------------------
Per training episode (reset seeds ``ctx.seeds(0, ·)``), per gated decision of the semi-MDP
``ResidualEnv``:

1. action ``u``: a sample of SAC's stochastic tanh-Gaussian actor, which starts as an almost
   zero residual with small noise (``init_mean_scale``, ``init_log_std``: the method starts as
   the ProMP, Silver et al. 2018); with ``random_warmup``, instead uniform in [-1, 1]^dim
   (dim = the number of ``residual_axes``, 3 by default) from a seeded generator while the
   buffer holds fewer than ``learning_starts`` transitions (SB3's warm-up);
2. ``ResidualEnv.step(u)`` → the k ≥ 1 base rewards up to the next decision;
3. the transition ``(s, u, Σ_{i<k} γⁱ rᵢ, s', done, γᵏ)`` goes into ``SmdpReplayBuffer``, whose
   per-transition discount γᵏ SB3's ``SAC.train`` uses in its target
   ``y = r + (1 − done) γᵏ (min_j Q̄_j(s', a') − α log π(a'|s'))`` (SMDP Q-learning; k = 1 for
   every decision of the ``always`` and ``variance`` gates);
4. once the buffer holds ``learning_starts`` transitions (and at least one), every
   ``train_freq`` decisions:
   ``SAC.train(gradient_steps, batch_size)`` (incremental updates; update-to-data ratio
   ``gradient_steps / train_freq``); for the first ``actor_burn_in`` stored transitions of it
   only the critics learn (critic burn-in, Silver et al. 2018; 0 by default).

The episode's end (phase 1, the task's last step, where success is judged) is treated as a true
terminal (``done = 1``, no bootstrap): the phase is part of the observation, so the finite horizon
is a property of the state, not a time limit cutting an infinite task.

At the protocol's curve budgets (``ctx.curve_budgets``: 0, K, 2K, ... training episodes) the
test policy (``SacConfig.test_policy``: by default seeded draws of the tanh-Gaussian actor, the
policy SAC optimises; or its squashed mean) is evaluated on the protocol's curve subset
(``ctx.curve_point``); after the last training episode ``train`` returns that policy and
the runner scores it on the whole held-out evaluation set (``resbench.protocol``). The test
policy's weights (``SacConfig.test_actor``) are by default a tracked copy, the moving average
of the actor's weights over its gradient steps (``ema``), or the actor's own (``last``), or the
actor at the end of the best window of training episodes (``best-window``; chosen from training
episodes only); ``_ActorSelection`` tracks all three in every run. Training
resets use the protocol's training stream (``ctx.train_seeds``), disjoint from it.

Determinism and checkpoints
---------------------------
SB3 is seeded with ``seed=ctx.seed`` (it seeds ``random``, numpy's and torch's global generators
— SB3 samples replay batches with ``np.random`` and actions with torch's global generator, so
they cannot be passed as arguments here); torch runs single-threaded on the CPU. Same seed, same
machine → the same record up to wall times (``wall_time_s`` and ``extra.time_split_s``, where
the run's time went: env, gradient steps, actor, curve evaluations).

When ``ctx.work_dir`` is set, each curve point and the end of training write
``residual_sac-<hash>.safetensors`` (policy = actor + critic + target critic, ``log_ent_coef``,
the three Adam optimizers' tensors, the replay buffer's arrays; a new file named by the first
16 hex digits of its SHA-256) and then ``residual_sac.json`` (config, counters, curve, the
optimizers' hyper-parameters, every RNG state as JSON lists, the tensor file's name and
SHA-256). The JSON is written last and atomically, so it marks a complete checkpoint; a run
killed between the two files still has the previous checkpoint whole (its JSON names its own
tensor file), and older tensor files go only after the new JSON is in place. Nothing is pickled.
``train`` resumes from a checkpoint in ``work_dir``: it rebuilds the model from the same seed, loads
every state and continues from the checkpoint's episode; the continuation is bit-identical to
the uninterrupted run (tested), because everything a run's future depends on — weights, optimizer
moments, buffer, all four RNG streams, the counters — is restored exactly, and the env's reset
restores the engine's post-build snapshot, so an episode does not depend on what ran before.
Each checkpoint also writes ``policy.safetensors`` (the actor alone); with the runner's
``policy.json`` beside it, ``load_policy`` rebuilds the trained policy (its test policy) from
those two files — the ProMP is refitted from the same demonstrations — for ``benchmark eval
--policy DIR`` and leaderboard artifacts.
"""

from __future__ import annotations

import copy
import json
import random
import time
from collections import deque
from contextlib import contextmanager, nullcontext
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Literal, get_args

import gymnasium as gym
import numpy as np
import torch
from safetensors.torch import load_file
from safetensors.torch import save as save_tensors
from stable_baselines3 import SAC
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.logger import Logger
from stable_baselines3.common.policies import ContinuousCritic
from stable_baselines3.common.preprocessing import get_action_dim
from stable_baselines3.sac.policies import SACPolicy
from stable_baselines3.common.type_aliases import ReplayBufferSamples

from resbench.baselines.base import Method, RunContext, Trained, check_episode_steps
from resbench.baselines.nominal import DemoConfig, fit_promp
from resbench.baselines.promp import ProMPConfig
from resbench.baselines.residual import (
    FEATURE_DIM, ResidualComposer, ResidualEnv, ResidualScale, make_gate, residual_policy)
from resbench.baselines.torch_state import (
    optimizer_from, optimizer_to, read_state, tensors_path, write_state)
from resbench.core.config import to_dict
from resbench.core.atomic import atomic_write

CHECKPOINT_JSON = "residual_sac.json"
CHECKPOINT_TENSORS = "residual_sac.safetensors"
"""The tensor file's name before it was named by its hash (still read, removed on saving)."""
_TENSORS_STEM = "residual_sac"
_CHECKPOINT_FORMAT = 3
"""3: with the tracked test actors (``_ActorSelection``)."""
TestActor = Literal["last", "ema", "best-window"]
TEST_ACTORS: tuple[str, ...] = get_args(TestActor)
RESIDUAL_AXES: dict[str, tuple[int, ...]] = {
    "pose": (0, 1, 2, 3, 4, 5), "position": (0, 1, 2), "lateral": (0, 1)}
"""``SacConfig.residual_axes``: the components of the residual ``u`` (6,) = [Δp/s_p, Δω/s_ω]
the learner acts on."""


def embed_action(a: np.ndarray, axes: tuple[int, ...]) -> np.ndarray:
    """The residual ``u`` (6,) of a learner action ``a`` on ``axes`` (the other components 0);
    ``a`` itself when it acts on all six."""
    if len(axes) == 6:
        return a
    u = np.zeros(6, dtype=np.asarray(a).dtype)
    u[list(axes)] = a
    return u


@dataclass(frozen=True)
class SacConfig:
    """Configuration of residual SAC (``residual-*`` methods). Unknown keys are an error."""

    gate: Literal["none", "always", "distance", "variance"] = "variance"
    """When the residual acts (``resbench.baselines.residual.make_gate``)."""
    gate_radius: float = 0.05
    """Distance gate: radius around the hole's mouth, metres (5 cm)."""
    gate_eps: float = 0.003
    """Variance gate: threshold ε on the ProMP's position std, metres (3 mm)."""
    residual_position_scale: float = 0.04
    """Largest residual translation per axis, metres (4 cm). 4 cm is the default (it was 2.5 cm
    before): on seeds 100–102 (never a study seed; variance gate, 50 episodes, translation-only
    residual) it averaged 0.80 / 0.84 success on PyBullet / SAPIEN against 0.60 / 0.38 at 2.5 cm,
    every seed ≥ 0.70 (``results/README.md``, "Residual SAC learner, round 9"); at 1 and 1.5 cm
    almost no training episode inserted. The exploration noise scales with the bound (≈ 0.09 of
    it per component at the entropy target), so the larger bound also explores more."""
    residual_rotation_scale: float = 0.02
    """Largest residual rotation-vector component, radians (0.02 rad ≈ 1.1°; see
    ``baselines/residual.py`` for why not more)."""
    last_action_feature: bool = True
    """Give the residual its previous action u_{t−1} as a feature (see ``baselines/residual.py``:
    it lets the residual hold a correction, like an integral term)."""
    residual_axes: Literal["pose", "position", "lateral"] = "position"
    """Which components of the residual the learner acts on (its action has that many
    dimensions; the others stay 0): ``pose``, all six (Δp, Δω); ``position``, the translation Δp
    (3); ``lateral``, Δp's x and y in the target frame (2), the components the scripted integral
    residual corrects (``experiments/scripted_residual.py``, 70–80 % on the variance gate, so
    the task does not need a vertical residual).
    ``position`` is the default (it was ``pose`` before): the controller tracks the orientation
    within ≈ 0.5° and the clearance is lateral, so the rotation components add exploration noise
    (tilt that jams the block) and nothing the task needs. On seeds 100–102 (never a study seed;
    variance gate, 50 episodes, γ 0.9, the moving-average actor) it scored level with ``pose``
    (mean 0.60 / 0.38 on PyBullet / SAPIEN against 0.60 / 0.35) and its training episodes
    inserted almost twice as often (104 of 300 against 58); ``lateral`` was worse (0.21 / 0.11),
    although the scripted lateral residual shows the physics needs no vertical component: the
    learner's successes lean on its vertical exploration (``results/README.md``, "Residual SAC
    learner, rounds 7 and 8")."""
    residual_mode: Literal["absolute", "incremental"] = "absolute"
    """``absolute``: the learner's action u_t is the residual. ``incremental``: it is a change,
    u_t = clip(u_{t−1} + ``residual_increment`` · a_t, ±1) (``baselines/residual.py``,
    "Incremental residual"): the integral term by construction. Needs ``last_action_feature``."""
    residual_increment: float = 0.1
    """Largest change of u per decision in the incremental mode, as a fraction of the scale
    (0.1: 4 mm of translation per 10 Hz step at the 4 cm scale)."""
    learning_rate: float = 3e-4
    """Adam learning rate of actor, critics and entropy coefficient."""
    buffer_size: int = 100_000
    """Replay buffer capacity, in decisions."""
    batch_size: int = 256
    """Minibatch size of one gradient step."""
    learning_starts: int = 200
    """Warm-up: transitions in the buffer before the first update (with the initial residual,
    or uniform random ones when ``random_warmup``); one per decision, the last n − 1 of an
    episode added when it ends with ``n_step`` > 1."""
    actor_burn_in: int = 0
    """Critic burn-in (Silver et al., "Residual Policy Learning", 2018): for this many stored
    transitions after ``learning_starts`` only the critics learn; the actor, α and their
    optimizers are held as they are, so the residual stays at its near-zero start until Q has
    seen the states the nominal visits. 0 = no burn-in (the actor learns from the first update
    on)."""
    random_warmup: bool = False
    """Act uniformly at random during the warm-up (SB3's default) instead of with the initial
    residual. Off by default: a uniform residual throws the set-point ±scale about at every step,
    so the warm-up data shows nothing of the states the nominal actually visits."""
    init_log_std: float = -2.0
    """Initial log σ (pre-tanh) of the residual's Gaussian: the bias of SB3's ``log_std`` layer.
    −2 gives σ ≈ 0.14, i.e. exploration of ≈ ±5.4 mm about the nominal at the 4 cm scale (SB3's
    default 0 gives σ = 1: a residual that is noise everywhere)."""
    init_mean_scale: float = 0.01
    """Factor applied to the initial weights and bias of the mean layer, so the initial residual
    is ≈ 0 and the method starts as the ProMP (Silver et al., "Residual Policy Learning", 2018,
    initialise the residual to zero)."""
    gradient_steps: int = 1
    """Gradient steps per update (update-to-data ratio = gradient_steps / train_freq). 1: on
    seeds 100–102 (not the study's; variance gate, PyBullet, 50 episodes) ratios 1 / 2 / 4 gave
    0.22 / 0.24 / 0.09 IQM success, so 1 matches 2 at half the gradient steps (``results/
    README.md``, "Residual SAC learner settings"); it was 2 before."""
    train_freq: int = 1
    """Decisions between two updates."""
    tau: float = 0.005
    """Polyak coefficient of the target critics."""
    gamma: float = 0.9
    """Discount per base (10 Hz) step; a decision spanning k steps bootstraps with γᵏ. 0.9 (a
    horizon of ≈ 10 steps, 1 s; a shorter horizon regularises a critic fitted from little data:
    Jiang et al. 2015, Amit et al. 2020): chosen together with ``test_actor = "ema"`` on seeds
    100–102 (never a study seed; variance gate, 50 episodes, both engines), where the two
    together averaged 0.60 (PyBullet) and 0.35 (SAPIEN) against 0.27 and 0.35 for 0.99 with the
    last actor (``results/README.md``, "Residual SAC learner, rounds 4–6"); it was 0.99 (SB3's)
    before."""
    net_arch: tuple[int, ...] = (256, 256)
    """Hidden layer sizes of the actor and of each critic."""
    n_critics: int = 2
    """Critics of the clipped double-Q target (the target takes their minimum)."""
    n_step: int = 1
    """Decisions per stored transition: with n > 1 each transition is an n-step return across
    gated decisions, ``(s_t, u_t, Σ_{j<n} (Π_{i<j} γ^{k_i}) R_{t+j}, s_{t+n}, γ^{Σ k})`` with
    ``R`` and ``k`` each decision's own discounted reward and base steps (the SMDP's n-step
    target; shorter at the episode's end). 1 = the one-decision SMDP transition."""
    critic_dropout: float = 0.0
    """Dropout rate after each hidden layer of the critics (DroQ, Hiraoka et al., ICLR 2022,
    use 0.01 with layer norm, which keeps a high update-to-data ratio from over-fitting the
    critics); 0 = SB3's plain critic."""
    critic_layer_norm: bool = False
    """Layer normalisation after each hidden layer of the critics (DroQ; RLPD, Ball et al. 2023)."""
    ent_coef: float = 0.1
    """Entropy coefficient α (its initial value when ``learn_ent_coef``)."""
    learn_ent_coef: bool = True
    """Tune α towards ``target_entropy`` (SB3's ``"auto_<ent_coef>"``)."""
    target_entropy_per_dim: float = -1.0
    """The entropy α is tuned towards, per action dimension (nats; SB3's ``target_entropy`` is
    dim(action) × this, dim(action) = 3 with ``residual_axes = "position"``). −1 is SB3's
    default −dim(action): a near-zero tanh-Gaussian residual then settles at
    σ ≈ exp(−1 − ½ ln 2πe) ≈ 0.09 per component, ≈ 3.5 mm of noise at the 4 cm scale, over three
    times the block's 1 mm clearance. Each nat lower divides that σ by e (−2: ≈ 1.3 mm)."""
    test_policy: Literal["mean", "sample"] = "sample"
    """What the trained residual does when it is evaluated (curve points, the score, ``benchmark
    eval``): ``sample`` (the default), a draw of the tanh-Gaussian actor as in training (SAC
    maximises the return of that stochastic policy), from a generator seeded at each episode's
    first step by the policy's seed and the episode's first observation, so an episode's outcome
    still depends on its reset seed alone (``_sampled_actor``); ``mean``, the actor's squashed
    mean action (SB3's deterministic ``predict``, the usual choice elsewhere, and what every
    policy saved before this field existed used). Training is the same either way. Chosen on
    seeds 100–102 (never a study seed): the sampled action beat the mean in 12 of 15 trained
    PyBullet policies and on 3 of 3 SAPIEN seeds (results/README, "Residual SAC learner, rounds
    2 and 3")."""
    test_actor: TestActor = "ema"
    """Whose weights the test policy uses (curve points, the score, the saved policy):
    ``last``, the actor at the end of training; ``ema``, an exponential moving average of the
    actor's weights over its gradient steps (weight averaging for stability, Nikishin et al.,
    "Improving Stability in Deep Reinforcement Learning with Weight Averaging", 2018; rate
    ``ema_tau``); ``best-window``, the actor at the end of the ``select_window`` consecutive
    training episodes with the most successes so far (ties: the later; before the first whole
    window, the initial actor) — a selection from the training episodes alone, never from
    evaluation episodes. Every run tracks all three (training does not depend on them) and saves
    each as ``actor-<name>.safetensors``, so one training run can be scored with each. ``ema``
    is the default (with ``gamma = 0.9``, see there): on seeds 100–102 the average scored higher
    than the last actor of the same training in 9 of 12 runs (both engines, γ 0.99 and 0.9), and
    ``best-window`` no higher (0.26 against 0.27 on PyBullet); it was ``last`` before. On the
    study's seeds the gain did not carry: over its 30 trained runs the average scored higher
    than the last actor on 16, lower on 11 (+0.016 on average; ``results/README.md``, the
    block-insertion study with γ 0.9)."""
    ema_tau: float = 0.005
    """``test_actor = "ema"``: the rate τ of θ̄ ← θ̄ + τ (θ − θ̄) per gradient step (SB3's Polyak
    rate of the target critics), applied once after each update's ``gradient_steps`` steps as
    θ̄ ← θ̄ + τ' (θ − θ̄), τ' = 1 − (1 − τ)^gradient_steps: the same as after every step at one
    gradient step per update (the default); with more, θ̄ moves towards the update's last
    weights only."""
    select_window: int = 10
    """``test_actor = "best-window"``: training episodes per window (the protocol's curve
    interval)."""
    demos: DemoConfig = field(default_factory=DemoConfig)
    """Demonstrations the ProMP is fitted to (the same as the ``promp`` method's)."""
    promp: ProMPConfig = field(default_factory=ProMPConfig)
    """ProMP hyper-parameters."""

    def __post_init__(self) -> None:
        positive = ("learning_rate", "buffer_size", "batch_size", "gradient_steps", "train_freq",
                    "n_step")
        for name in positive:
            if not getattr(self, name) > 0:
                raise ValueError(f"SacConfig.{name} must be > 0, got {getattr(self, name)!r}")
        for name in ("learning_starts", "actor_burn_in"):
            if getattr(self, name) < 0:
                raise ValueError(f"SacConfig.{name} must be >= 0, got {getattr(self, name)}")
        if not 0 < self.tau <= 1 or not 0 <= self.gamma <= 1:
            raise ValueError(f"SacConfig: need 0 < tau <= 1 and 0 <= gamma <= 1, got tau="
                             f"{self.tau}, gamma={self.gamma}")
        if not self.net_arch or any(n < 1 for n in self.net_arch):
            raise ValueError(f"SacConfig.net_arch must list positive layer sizes, got "
                             f"{self.net_arch!r}")
        if not np.isfinite(self.target_entropy_per_dim):
            raise ValueError(f"SacConfig.target_entropy_per_dim must be a finite number, got "
                             f"{self.target_entropy_per_dim!r}")
        if not self.ent_coef > 0:
            raise ValueError(f"SacConfig.ent_coef must be > 0, got {self.ent_coef}")
        if self.n_critics < 1 or not 0 <= self.critic_dropout < 1:
            raise ValueError(f"SacConfig: need n_critics >= 1 and 0 <= critic_dropout < 1, got "
                             f"n_critics={self.n_critics}, critic_dropout={self.critic_dropout}")
        for name in ("gate_radius", "gate_eps"):
            if not getattr(self, name) > 0:
                raise ValueError(f"SacConfig.{name} must be > 0, got {getattr(self, name)!r}")
        for name in ("residual_position_scale", "residual_rotation_scale", "init_mean_scale"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"SacConfig.{name} must be >= 0, got {getattr(self, name)!r}")
        if not 0 < self.residual_increment <= 1:
            raise ValueError(f"SacConfig.residual_increment must be in (0, 1], got "
                             f"{self.residual_increment!r}")
        if self.residual_axes not in RESIDUAL_AXES:
            raise ValueError(f"SacConfig.residual_axes must be one of {', '.join(RESIDUAL_AXES)}, "
                             f"got {self.residual_axes!r}")
        if self.test_policy not in ("mean", "sample"):
            raise ValueError(f"SacConfig.test_policy must be 'mean' or 'sample', got "
                             f"{self.test_policy!r}")
        if self.test_actor not in TEST_ACTORS:
            raise ValueError(f"SacConfig.test_actor must be one of {', '.join(TEST_ACTORS)}, "
                             f"got {self.test_actor!r}")
        if not 0 < self.ema_tau <= 1:
            raise ValueError(f"SacConfig.ema_tau must be in (0, 1], got {self.ema_tau!r}")
        if not (isinstance(self.select_window, int) and self.select_window >= 1):
            raise ValueError(f"SacConfig.select_window must be an integer >= 1, got "
                             f"{self.select_window!r}")
        if self.residual_mode == "incremental" and not self.last_action_feature:
            raise ValueError("SacConfig: residual_mode = 'incremental' needs "
                             "last_action_feature = true (u_{t-1} is part of the state)")

    @property
    def scale(self) -> ResidualScale:
        return ResidualScale(self.residual_position_scale, self.residual_rotation_scale)

    @property
    def axes(self) -> tuple[int, ...]:
        """The components of ``u`` the learner acts on (``residual_axes``)."""
        return RESIDUAL_AXES[self.residual_axes]

    @property
    def increment(self) -> float | None:
        """The composer's ``increment``: None in the absolute mode."""
        return self.residual_increment if self.residual_mode == "incremental" else None

    @property
    def sb3_ent_coef(self) -> str | float:
        """SB3's ``ent_coef`` argument."""
        return f"auto_{self.ent_coef}" if self.learn_ent_coef else float(self.ent_coef)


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
        # n_envs == 1 here (asserted in ResidualSacMethod), so the env index is 0.
        samples = super()._get_samples(batch_inds, env)
        disc = self.discounts[batch_inds, 0].reshape(-1, 1)
        return samples._replace(discounts=self.to_torch(disc))

    ARRAYS = ("observations", "next_observations", "actions", "rewards", "dones", "timeouts",
              "discounts")
    """The arrays a checkpoint stores."""


class ActorLossCritic(ContinuousCritic):
    """SB3's critic, whose weights take no gradient from the actor's loss.

    SB3's ``SAC.train`` backpropagates the actor's loss ``α log π − min_j Q_j(s, a_π)`` through
    the critics to ``a_π``, and autograd also computes the critics' weight gradients on the way,
    which nothing uses: the actor's optimizer steps only the actor, and the critic's next update
    zeroes them before its own backward pass. A forward pass whose ``actions`` require gradient
    (that call, and only it: the critic's own loss uses the buffer's actions, the target runs
    under ``no_grad``) therefore runs with the weights' ``requires_grad`` off, which skips those
    products. Every value and every update is the same bits (tested); with Adam's ``foreach``
    step (``_build_model``), SB3's own update takes 1.10× as long idle (``python
    experiments/bench_sac_update.py --widths 256 --sb3-update``: 14.7 against 13.4 ms)."""

    def forward(self, obs: torch.Tensor, actions: torch.Tensor) -> tuple[torch.Tensor, ...]:
        if not (torch.is_grad_enabled() and actions.requires_grad):
            return super().forward(obs, actions)
        weights = [p for p in self.parameters() if p.requires_grad]
        for p in weights:
            p.requires_grad_(False)
        try:
            return super().forward(obs, actions)
        finally:
            for p in weights:
                p.requires_grad_(True)


@contextmanager
def sb3_own_update(model: SAC):
    """For the duration, ``model`` updates as SB3 alone would: its critics compute the weight
    gradients of the actor's loss (``ContinuousCritic.forward``; patched on the class, so every
    model in this process) and its Adam optimizers step parameter by parameter (``foreach``
    off). The reference that ``ActorLossCritic`` and the ``foreach`` step are measured and
    tested against."""
    groups = [g for o in (model.actor.optimizer, model.critic.optimizer) for g in o.param_groups]
    own, foreach = ActorLossCritic.forward, [g["foreach"] for g in groups]
    ActorLossCritic.forward = ContinuousCritic.forward
    for g in groups:
        g["foreach"] = False
    try:
        yield
    finally:
        ActorLossCritic.forward = own
        for g, f in zip(groups, foreach):
            g["foreach"] = f


class RegularizedCritic(ActorLossCritic):
    """SB3's critic with each hidden layer ``Linear → Dropout → LayerNorm → ReLU`` (DroQ's
    order), the output layer plain; everything else (features, n critics, forward) is SB3's."""

    def __init__(self, observation_space, action_space, net_arch: list[int],
                 features_extractor, features_dim: int, activation_fn=torch.nn.ReLU,
                 normalize_images: bool = True, n_critics: int = 2,
                 share_features_extractor: bool = True, dropout: float = 0.0,
                 layer_norm: bool = False):
        super().__init__(observation_space, action_space, net_arch, features_extractor,
                         features_dim, activation_fn, normalize_images, n_critics,
                         share_features_extractor)
        in_dim = features_dim + get_action_dim(self.action_space)
        act = activation_fn
        self.q_networks = []
        for idx in range(self.n_critics):
            layers, d = [], in_dim
            for width in net_arch:
                layers.append(torch.nn.Linear(d, width))
                if dropout > 0:
                    layers.append(torch.nn.Dropout(dropout))
                if layer_norm:
                    layers.append(torch.nn.LayerNorm(width))
                layers.append(act())
                d = width
            layers.append(torch.nn.Linear(d, 1))
            q_net = torch.nn.Sequential(*layers)
            self.add_module(f"qf{idx}", q_net)      # replaces SB3's plain qf{idx}
            self.q_networks.append(q_net)


class RegularizedSacPolicy(SACPolicy):
    """SB3's ``MlpPolicy`` for SAC whose critics are :class:`RegularizedCritic` when dropout or
    layer norm is asked for, else :class:`ActorLossCritic` (SB3's critic, built with the same
    draws of torch's generator, so the same initial weights as ``MlpPolicy``)."""

    def __init__(self, *args, critic_dropout: float = 0.0, critic_layer_norm: bool = False,
                 **kwargs):
        self._critic_reg = {"dropout": critic_dropout, "layer_norm": critic_layer_norm}
        super().__init__(*args, **kwargs)

    def make_critic(self, features_extractor=None) -> ContinuousCritic:
        critic_kwargs = self._update_features_extractor(self.critic_kwargs, features_extractor)
        if self._critic_reg["dropout"] > 0 or self._critic_reg["layer_norm"]:
            return RegularizedCritic(**critic_kwargs, **self._critic_reg).to(self.device)
        return ActorLossCritic(**critic_kwargs).to(self.device)


class _SpacesOnly(gym.Env):
    """Carries the residual's spaces to SB3's constructor; never stepped."""

    def __init__(self, observation_space: gym.spaces.Space, action_space: gym.spaces.Space):
        self.observation_space, self.action_space = observation_space, action_space

    def reset(self, *, seed=None, options=None):
        raise RuntimeError("_SpacesOnly is not an environment")

    def step(self, action):
        raise RuntimeError("_SpacesOnly is not an environment")


@dataclass
class _Counters:
    episodes: int = 0
    """Training episodes done."""
    decisions: int = 0
    """Gated decisions taken."""
    stored: int = 0
    """Transitions added to the buffer: the decisions, less (with ``n_step`` > 1) the last
    n − 1 of the running episode, which are held back until n have built up or it ends."""
    base_steps: int = 0
    """Base env steps of training episodes."""
    no_decision_episodes: int = 0
    """Training episodes without any gated step."""
    updates: int = 0
    """Gradient steps done."""
    successes: int = 0
    """Training episodes that ended in success (exploration diagnostic)."""
    sim_s: float = 0.0
    """Wall time in the env during training (resets and steps: physics + 1 kHz controller +
    task code), s."""
    gradient_s: float = 0.0
    """Wall time in ``SAC.train`` (gradient steps), s."""
    act_s: float = 0.0
    """Wall time choosing actions (actor forward), s."""
    eval_s: float = 0.0
    """Wall time of the curve points' evaluations, s."""


class _ActorSelection:
    """The candidate test actors of ``SacConfig.test_actor``, tracked in every run: the weight
    average (``ema``) and the best training window's actor (``best-window``). Copies of the
    actor that training never reads, so a run's training is the same whichever is tested."""

    def __init__(self, model: SAC, tau: float, window: int):
        self.model, self.tau, self.window = model, tau, window
        self.ema, self.best = _frozen_copy(model.actor), _frozen_copy(model.actor)
        self.recent: deque[int] = deque(maxlen=window)
        """Success (0/1) of the last ``window`` training episodes."""
        self.best_rate = -1.0
        """Success rate of the best window so far (−1: no whole window yet)."""
        self.best_episode = 0
        """Training episodes done when ``best`` was copied (0: the initial actor)."""

    def actor(self, name: str):
        actors = dict(zip(TEST_ACTORS, (self.model.actor, self.ema, self.best)))
        return actors[name]

    def after_update(self, steps: int) -> None:
        """``steps`` gradient steps were taken: θ̄ ← θ̄ + τ' (θ − θ̄), τ' = 1 − (1 − τ)^steps."""
        t = 1.0 - (1.0 - self.tau) ** steps
        with torch.no_grad():
            for avg, p in zip(self.ema.parameters(), self.model.actor.parameters()):
                avg.lerp_(p, t)

    def after_episode(self, success: bool, episodes: int) -> None:
        """Training episode number ``episodes`` (counted from 1) ended with ``success``."""
        self.recent.append(int(bool(success)))
        if len(self.recent) == self.window:
            rate = sum(self.recent) / self.window
            if rate >= self.best_rate:
                self.best.load_state_dict(self.model.actor.state_dict())
                self.best_rate, self.best_episode = rate, episodes

    def state(self, tensors: dict[str, torch.Tensor]) -> dict:
        """Put the copies' weights into ``tensors``; return the rest as JSON."""
        for name, module in (("ema", self.ema), ("best", self.best)):
            for k, v in module.state_dict().items():
                tensors[f"select.{name}.{k}"] = v.detach().clone().contiguous()
        return {"recent": list(self.recent), "best_rate": self.best_rate,
                "best_episode": self.best_episode}

    def restore(self, meta: dict, tensors: dict[str, torch.Tensor]) -> None:
        for name, module in (("ema", self.ema), ("best", self.best)):
            prefix = f"select.{name}."
            module.load_state_dict({k[len(prefix):]: v for k, v in tensors.items()
                                    if k.startswith(prefix)})
        if "successes" in meta:     # checkpoints before ``recent``: every episode's outcome
            meta = dict(meta, recent=meta["successes"][-self.window:])
        self.recent = deque((int(x) for x in meta["recent"]), maxlen=self.window)
        self.best_rate, self.best_episode = float(meta["best_rate"]), int(meta["best_episode"])


def _frozen_copy(actor):
    """An independent copy of SB3's actor (weights only: no optimizer, no gradients)."""
    optimizer = getattr(actor, "optimizer", None)
    actor.optimizer = None
    try:
        twin = copy.deepcopy(actor)
    finally:
        actor.optimizer = optimizer
    twin.requires_grad_(False)
    twin.set_training_mode(False)
    return twin


class ResidualSacMethod(Method):
    """Residual SAC over the ProMP with a gate (module docstring)."""

    config_class = SacConfig
    policy_class = "residual-sac"

    # -- building ------------------------------------------------------------------------------
    def _build_model(self, seed: int) -> SAC:
        c = self.config
        dim = FEATURE_DIM if c.last_action_feature else FEATURE_DIM - 6
        obs_space = gym.spaces.Box(-np.inf, np.inf, (dim,), np.float32)
        act_space = gym.spaces.Box(-1.0, 1.0, (len(c.axes),), np.float32)
        # Adam's multi-tensor (``foreach``) step: the same arithmetic as its per-parameter loop,
        # the same bits (tested), in fewer calls (see ``ActorLossCritic`` for the gain).
        policy_kwargs = {"net_arch": list(c.net_arch), "n_critics": c.n_critics,
                         "critic_dropout": c.critic_dropout,
                         "critic_layer_norm": c.critic_layer_norm,
                         "optimizer_kwargs": {"foreach": True}}
        model = SAC(RegularizedSacPolicy,
                    _SpacesOnly(obs_space, act_space),
                    learning_rate=c.learning_rate, buffer_size=c.buffer_size,
                    batch_size=c.batch_size, tau=c.tau, gamma=c.gamma, ent_coef=c.sb3_ent_coef,
                    target_entropy=float(c.target_entropy_per_dim * act_space.shape[0]),
                    replay_buffer_class=SmdpReplayBuffer,
                    replay_buffer_kwargs={"handle_timeout_termination": False},
                    policy_kwargs=policy_kwargs, seed=seed, device="cpu",
                    verbose=0)
        model.set_logger(Logger(folder=None, output_formats=[]))
        with torch.no_grad():  # start as the ProMP, with small exploration (see the config)
            model.actor.mu.weight.mul_(c.init_mean_scale)
            model.actor.mu.bias.mul_(c.init_mean_scale)
            model.actor.log_std.bias.fill_(c.init_log_std)
        assert model.replay_buffer.n_envs == 1
        return model

    # -- train ---------------------------------------------------------------------------------
    def train(self, ctx: RunContext) -> Trained:
        c = self.config
        torch.set_num_threads(1)
        promp = fit_promp(ctx, c.demos, c.promp)
        T = ctx.max_episode_steps
        gate = make_gate(c.gate, promp, T, radius=c.gate_radius, eps=c.gate_eps)
        model = self._build_model(ctx.seed)
        explore = np.random.default_rng(np.random.SeedSequence([ctx.seed, 2]))
        counters, curve = _Counters(), []
        selection = _ActorSelection(model, c.ema_tau, c.select_window)
        resumed_from = None
        work_dir = Path(ctx.work_dir) if ctx.work_dir is not None else None
        if work_dir is not None and (work_dir / CHECKPOINT_JSON).exists():
            counters, curve = load_checkpoint(work_dir, self, ctx, model, explore, selection)
            resumed_from = counters.episodes
            if counters.episodes > ctx.train_episodes:
                raise ValueError(f"the checkpoint in {work_dir} has {counters.episodes} "
                                 f"training episodes, more than the {ctx.train_episodes} asked "
                                 f"for; use a fresh work_dir")
        policy = _test_policy(model, ResidualComposer(promp, gate, c.scale, T,
                                                      c.last_action_feature, c.increment),
                              c.test_policy, ctx.seed, selection.actor(c.test_actor),
                              axes=c.axes)
        env = ctx.make_env()
        try:
            renv = ResidualEnv(env, promp, gate, c.scale, T, reset_seeds=ctx.train_seeds,
                               last_action_feature=c.last_action_feature,
                               increment=c.increment)
            renv.seeds_used = counters.episodes
            budgets = set(ctx.curve_budgets)

            def checkpoint() -> None:
                if work_dir is not None:
                    save_checkpoint(work_dir, self, ctx, model, explore, counters, curve,
                                    selection)
                    save_policy(work_dir, self, ctx, model, selection)

            while True:
                done_points = {p["train_episodes"] for p in curve}
                if counters.episodes in budgets and counters.episodes not in done_points:
                    t0 = time.perf_counter()
                    curve.append(ctx.curve_point(env, policy, counters.episodes,
                                                 decisions=counters.decisions))
                    counters.eval_s += time.perf_counter() - t0
                    checkpoint()
                if counters.episodes >= ctx.train_episodes:
                    break
                self._train_episode(model, renv, explore, counters, selection)
                last = f", last curve point {curve[-1]['success_rate']:.0%}" if curve else ""
                ctx.progress(counters.episodes, ctx.train_episodes,
                             f"decisions {counters.decisions}{last}")
            checkpoint()
        finally:
            env.close()
        extra = {
            "decisions": counters.decisions,
            "base_steps": counters.base_steps,
            "gated_fraction": counters.decisions / max(counters.base_steps, 1),
            "no_decision_episodes": counters.no_decision_episodes,
            "gradient_steps": counters.updates,
            "train_successes": counters.successes,
            "test_actor": {"name": c.test_actor, "best_window_rate": selection.best_rate,
                           "best_window_episode": selection.best_episode},
            "resumed_from_episode": resumed_from,
            # Where the time went (s; the run's, summed over resumes): env (physics, the 1 kHz
            # controller, task code), gradient steps, actor forward passes, curve evaluations.
            "time_split_s": {"sim": counters.sim_s, "gradient": counters.gradient_s,
                             "act": counters.act_s, "eval": counters.eval_s},
        }
        return Trained(policy=policy, curve=curve, extra=extra, checkpoint=work_dir)

    def _train_episode(self, model: SAC, renv: ResidualEnv, explore: np.random.Generator,
                       counters: _Counters, selection: _ActorSelection | None = None) -> None:
        """One training episode of the semi-MDP (steps 1–4 of the module docstring)."""
        c = self.config
        buffer: SmdpReplayBuffer = model.replay_buffer
        steps_before = renv.base_steps
        clock = time.perf_counter
        t0 = clock()
        obs, info = renv.reset()
        counters.sim_s += clock() - t0
        pending: list = []          # decisions not yet stored (n_step > 1), this episode only
        if info["decision"]:
            done = False
            while not done:
                t0 = clock()
                if c.random_warmup and counters.stored < c.learning_starts:
                    u = explore.uniform(-1.0, 1.0, len(c.axes)).astype(np.float32)
                else:
                    u = model.policy.predict(obs, deterministic=False)[0]
                t1 = clock()
                next_obs, _, terminated, truncated, info = renv.step(embed_action(u, c.axes))
                counters.act_s += t1 - t0
                counters.sim_s += clock() - t1
                done = terminated or truncated
                k = info["n_steps"]
                reward = sum(c.gamma ** i * r for i, r in enumerate(info["rewards"]))
                pending.append((obs, u, reward, c.gamma ** k))
                for tr in n_step_transitions(pending, next_obs, done, c.n_step):
                    buffer.add(tr[0][None], tr[3][None], tr[1][None], np.array([tr[2]]),
                               np.array([tr[4]]), [{"discount": tr[5]}])
                    counters.stored += 1
                counters.decisions += 1
                model.num_timesteps += 1
                if counters.stored >= max(c.learning_starts, 1) and \
                        counters.decisions % c.train_freq == 0:
                    t0 = clock()
                    burn_in = counters.stored < c.learning_starts + c.actor_burn_in
                    with _actor_held(model) if burn_in else nullcontext():
                        model.train(gradient_steps=c.gradient_steps, batch_size=c.batch_size)
                    if selection is not None:
                        selection.after_update(c.gradient_steps)
                    counters.gradient_s += clock() - t0
                    counters.updates += c.gradient_steps
                obs = next_obs
        else:
            counters.no_decision_episodes += 1
        success = bool(info["base"]["success"])
        counters.successes += int(success)
        counters.base_steps += renv.base_steps - steps_before
        counters.episodes += 1
        if selection is not None:
            selection.after_episode(success, counters.episodes)


@contextmanager
def _actor_held(model: SAC):
    """Run SB3's update with the actor and α unchanged (``SacConfig.actor_burn_in``): their
    weights and optimizer states are put back afterwards, so only the critics (and their
    targets) move."""
    held = [copy.deepcopy(model.actor.state_dict()),
            copy.deepcopy(model.actor.optimizer.state_dict())]
    if model.log_ent_coef is not None:
        held += [model.log_ent_coef.detach().clone(),
                 copy.deepcopy(model.ent_coef_optimizer.state_dict())]
    try:
        yield
    finally:
        model.actor.load_state_dict(held[0])
        model.actor.optimizer.load_state_dict(held[1])
        if model.log_ent_coef is not None:
            with torch.no_grad():
                model.log_ent_coef.copy_(held[2])
            model.ent_coef_optimizer.load_state_dict(held[3])


# ----------------------------------------------------------------------------- checkpoints
def _optimizers(model: SAC) -> dict[str, torch.optim.Optimizer]:
    opts = {"actor": model.actor.optimizer, "critic": model.critic.optimizer}
    if model.ent_coef_optimizer is not None:
        opts["ent_coef"] = model.ent_coef_optimizer
    return opts


def _identity(method: ResidualSacMethod, ctx: RunContext) -> dict:
    return {"config": to_dict(method.config), "seed": ctx.seed,
            "max_episode_steps": ctx.max_episode_steps}


def save_checkpoint(work_dir: Path, method: ResidualSacMethod, ctx: RunContext, model: SAC,
                    explore: np.random.Generator, counters: _Counters, curve: list[dict],
                    selection: _ActorSelection) -> None:
    """Write the tensor file, then the JSON that commits it (module docstring)."""
    work_dir.mkdir(parents=True, exist_ok=True)
    tensors: dict[str, torch.Tensor] = {}
    for k, v in model.policy.state_dict().items():
        tensors[f"policy.{k}"] = v.detach().clone().contiguous()
    if model.log_ent_coef is not None:
        tensors["log_ent_coef"] = model.log_ent_coef.detach().clone().contiguous()
    opts = {name: optimizer_to(f"optim.{name}", opt, tensors)
            for name, opt in _optimizers(model).items()}
    buf: SmdpReplayBuffer = model.replay_buffer
    n = buf.buffer_size if buf.full else buf.pos
    for name in SmdpReplayBuffer.ARRAYS:
        arr = np.ascontiguousarray(getattr(buf, name)[:n])
        tensors[f"buffer.{name}"] = torch.from_numpy(arr.astype(np.float32, copy=False).copy())
    np_state = np.random.get_state()
    py_state = random.getstate()
    meta = {
        "format": _CHECKPOINT_FORMAT,
        "identity": _identity(method, ctx),
        "counters": vars(counters).copy(),
        "sb3": {"n_updates": model._n_updates, "num_timesteps": model.num_timesteps},
        "buffer": {"pos": buf.pos, "full": buf.full, "stored": n},
        "optimizers": opts,
        "rng": {
            "numpy_global": [np_state[0], np_state[1].tolist(), int(np_state[2]),
                             int(np_state[3]), float(np_state[4])],
            "python": [py_state[0], list(py_state[1]), py_state[2]],
            "torch": torch.get_rng_state().tolist(),
            "explore": explore.bit_generator.state,
        },
        "curve": curve,
        "selection": selection.state(tensors),
    }
    write_state(work_dir, _TENSORS_STEM, tensors, meta, CHECKPOINT_JSON,
                also_remove=(CHECKPOINT_TENSORS,))


def checkpoint_tensors(work_dir: Path) -> Path:
    """The tensor file that ``work_dir``'s checkpoint JSON commits (older checkpoints, without
    ``tensors_file``, used the fixed name ``CHECKPOINT_TENSORS``)."""
    return tensors_path(work_dir, json.loads((Path(work_dir) / CHECKPOINT_JSON).read_text()),
                        CHECKPOINT_TENSORS)


def load_checkpoint(work_dir: Path, method: ResidualSacMethod, ctx: RunContext, model: SAC,
                    explore: np.random.Generator, selection: _ActorSelection
                    ) -> tuple[_Counters, list[dict]]:
    """Restore ``model``, the RNGs, ``explore`` and ``selection`` in place; return counters and
    curve.
    Raises ``ValueError`` if the checkpoint belongs to another configuration."""
    meta = json.loads((work_dir / CHECKPOINT_JSON).read_text())
    if meta.get("format") != _CHECKPOINT_FORMAT:
        raise ValueError(f"{work_dir / CHECKPOINT_JSON}: checkpoint format {meta.get('format')!r}"
                         f", expected {_CHECKPOINT_FORMAT}; use a fresh work_dir")
    if meta["identity"] != _identity(method, ctx):
        raise ValueError(f"the checkpoint in {work_dir} was written by another configuration or "
                         f"seed ({meta['identity']}); delete it or use another work_dir")
    tensors = read_state(work_dir, meta, CHECKPOINT_JSON,
                         f"delete {CHECKPOINT_JSON} to restart the run", CHECKPOINT_TENSORS)
    model.policy.load_state_dict({k[len("policy."):]: v for k, v in tensors.items()
                                  if k.startswith("policy.")})
    if model.log_ent_coef is not None:
        with torch.no_grad():
            model.log_ent_coef.copy_(tensors["log_ent_coef"])
    for name, opt in _optimizers(model).items():
        opt.load_state_dict(optimizer_from(meta["optimizers"][name], tensors))
    buf: SmdpReplayBuffer = model.replay_buffer
    n = meta["buffer"]["stored"]
    for name in SmdpReplayBuffer.ARRAYS:
        arr = getattr(buf, name)
        arr[:n] = tensors[f"buffer.{name}"].numpy().astype(arr.dtype)
    buf.pos, buf.full = meta["buffer"]["pos"], meta["buffer"]["full"]
    model._n_updates = meta["sb3"]["n_updates"]
    model.num_timesteps = meta["sb3"]["num_timesteps"]
    rng = meta["rng"]
    s = rng["numpy_global"]
    np.random.set_state((s[0], np.array(s[1], dtype=np.uint32), s[2], s[3], s[4]))
    random.setstate((rng["python"][0], tuple(rng["python"][1]), rng["python"][2]))
    torch.set_rng_state(torch.tensor(rng["torch"], dtype=torch.uint8))
    explore.bit_generator.state = rng["explore"]
    selection.restore(meta["selection"], tensors)
    return _Counters(**meta["counters"]), meta["curve"]


# ----------------------------------------------------------------------------- evaluation
def _deterministic_actor(model: SAC, weights=None) -> Callable[[np.ndarray], np.ndarray]:
    """The squashed mean action ``u = tanh(μ(features))`` of the model's actor, or of
    ``weights`` (another actor module of the same shape): SB3's ``predict`` of that actor (an
    SB3 ``Actor`` is a ``BasePolicy`` that squashes its output)."""
    net = model.actor if weights is None else weights

    def actor(features: np.ndarray) -> np.ndarray:
        return net.predict(features, deterministic=True)[0]
    return actor


def _sampled_actor(model: SAC, seed: int, weights=None):
    """``(actor, reseed)``: ``actor(features)`` draws ``u = tanh(μ + σ ε)``, ε ~ N(0, I), from the
    actor's Gaussian (SB3's ``get_action_dist_params``: the same μ and clamped log σ it samples
    in training; of ``weights`` if given, another actor module); ``reseed(obs)`` restarts ε's
    generator from ``seed`` and ``obs``."""
    net = model.actor if weights is None else weights
    rng = np.random.default_rng(0)

    def reseed(obs: np.ndarray) -> None:
        nonlocal rng
        bits = np.frombuffer(np.ascontiguousarray(obs, dtype=np.float64).tobytes(), np.uint32)
        rng = np.random.default_rng([int(seed) & 0xFFFFFFFF, *bits.tolist()])

    def actor(features: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            mean, log_std, _ = net.get_action_dist_params(
                torch.as_tensor(np.asarray(features, dtype=np.float32)[None]))
        mu, sigma = mean.numpy()[0].astype(float), np.exp(log_std.numpy()[0].astype(float))
        return np.tanh(mu + sigma * rng.standard_normal(mu.shape)).astype(np.float32)
    return actor, reseed


def _test_policy(model: SAC, composer: ResidualComposer, test_policy: str, seed: int,
                 weights=None, *, axes: tuple[int, ...]):
    """The evaluated policy (``SacConfig.test_policy``): the composer with the actor's mean, or
    with its seeded samples (reseeded at each episode's step 0); the actor is the model's or
    ``weights`` (``SacConfig.test_actor``), acting on the residual's components ``axes``."""
    if test_policy == "mean":
        mean = _deterministic_actor(model, weights)
        return residual_policy(composer, lambda f: embed_action(mean(f), axes))
    actor, reseed = _sampled_actor(model, seed, weights)
    inner = residual_policy(composer, lambda f: embed_action(actor(f), axes))

    def policy(obs: np.ndarray, step: int) -> np.ndarray:
        if step == 0:
            reseed(obs)
        return inner(obs, step)
    return policy


@dataclass
class _DemoSource:
    demos: Callable[[int, int], np.ndarray]


POLICY_TENSORS = "policy.safetensors"
"""The saved policy alone (the actor's weights): what ``benchmark eval`` and a leaderboard
artifact need, without the training state (critics, optimizers, replay buffer, RNGs)."""


def actor_file(name: str) -> str:
    """The file ``save_policy`` writes the ``test_actor`` candidate ``name`` to."""
    if name not in TEST_ACTORS:
        raise ValueError(f"unknown test actor {name!r}; expected one of {', '.join(TEST_ACTORS)}")
    return f"actor-{name}.safetensors"


def save_policy(work_dir: Path, method: "ResidualSacMethod", ctx: RunContext, model: SAC,
                selection: _ActorSelection | None = None) -> Path:
    """Write the test actor's weights (``SacConfig.test_actor``) to
    ``work_dir/policy.safetensors`` and what rebuilds the policy (config, seed, episode length,
    files) to ``policy.json``, atomically, weights first; with ``selection``, each candidate
    test actor to ``actor_file(name)`` too. The runner adds the run's provenance to
    ``policy.json``."""
    work_dir = Path(work_dir)

    def weights(module) -> bytes:
        return save_tensors({k: v.detach().clone().contiguous()
                             for k, v in module.state_dict().items()})
    chosen = model.actor
    if selection is not None:
        chosen = selection.actor(method.config.test_actor)
        for name in TEST_ACTORS:
            with atomic_write(work_dir / actor_file(name), "wb") as f:
                f.write(weights(selection.actor(name)))
    with atomic_write(work_dir / POLICY_TENSORS, "wb") as f:
        f.write(weights(chosen))
    with atomic_write(work_dir / "policy.json") as f:
        json.dump({"format": 1, "policy_class": method.policy_class,
                   "config": to_dict(method.config), "seed": ctx.seed,
                   "max_episode_steps": ctx.max_episode_steps, "files": [POLICY_TENSORS]}, f)
    return work_dir / POLICY_TENSORS


def load_policy(work_dir: Path, demos: Callable[[int, int], np.ndarray],
                max_episode_steps: int) -> tuple[Callable[[np.ndarray, int], np.ndarray], dict]:
    """The residual policy saved in ``work_dir`` (with its config's test policy) and its identity.

    Reads only ``policy.json`` (``save_policy``: the method config, the seed and the episode
    length of training) and ``policy.safetensors`` (the actor's weights);
    ``demos(n, seed)`` gives the task's demonstrations (the ProMP is refitted from them, as in
    training). Raises ``ValueError`` if a file is missing or damaged, or if the episode length
    differs from training's.
    """
    work_dir = Path(work_dir)
    jpath, tpath = work_dir / "policy.json", work_dir / POLICY_TENSORS
    try:
        meta = json.loads(jpath.read_text())
        tensors = load_file(str(tpath))
    except (OSError, json.JSONDecodeError, Exception) as e:  # safetensors raises its own errors
        raise ValueError(f"{work_dir} holds no readable residual-SAC policy ({type(e).__name__}: "
                         f"{e}); pass the directory a training run printed (OUT/.work/...)") \
            from None
    if not isinstance(meta, dict) or meta.get("policy_class") != "residual-sac":
        raise ValueError(f"{jpath}: not a residual-sac policy")
    check_episode_steps(meta, max_episode_steps, work_dir)
    from resbench.core.config import apply_overrides
    config = meta.get("config")
    if isinstance(config, dict):
        # a policy saved before ``test_policy`` existed was scored with its mean action, one
        # saved before ``test_actor`` existed holds the last actor's weights, and one saved
        # before ``residual_axes`` existed acts on the whole pose
        config = {"test_policy": "mean", "test_actor": "last", "residual_axes": "pose", **config}
    method = ResidualSacMethod(apply_overrides(SacConfig(), config, "policy config"))
    c = method.config
    model = method._build_model(int(meta["seed"]))
    try:
        model.actor.load_state_dict(tensors)
    except RuntimeError as e:
        raise ValueError(f"{tpath}: the weights do not fit the policy's network ({e})") from None
    promp = fit_promp(_DemoSource(demos), c.demos, c.promp)
    gate = make_gate(c.gate, promp, max_episode_steps, radius=c.gate_radius, eps=c.gate_eps)
    composer = ResidualComposer(promp, gate, c.scale, max_episode_steps, c.last_action_feature,
                                c.increment)
    return _test_policy(model, composer, c.test_policy, int(meta["seed"]), axes=c.axes), {
        "class": "residual-sac", "seed": meta["seed"], "config": meta["config"]}
