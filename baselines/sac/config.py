"""Configuration of residual SAC (the ``residual-*`` methods) and the residual's axes.

Every field has a docstring (``benchmark info residual-variance-gate`` lists them with their
effective defaults); unknown keys and out-of-range values are an error.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal, get_args

import numpy as np

from resbench.baselines.priors.nominal import DemoConfig
from resbench.baselines.priors.promp import ProMPConfig
from resbench.baselines.residual.promp_composition import ResidualScale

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
    """When the residual acts (``resbench.baselines.residual.gates.make_gate``)."""
    gate_radius: float = 0.05
    """Distance gate: radius around the hole's mouth, metres (5 cm)."""
    gate_eps: float = 0.003
    """Variance gate: threshold ε on the ProMP's position std, metres (3 mm)."""
    residual_position_scale: float = 0.04
    """Largest residual translation per axis, metres (4 cm). SAC's exploration noise scales with
    the bound (≈ 0.09 of it per component at the entropy target), so the bound sets how far the
    residual explores as well as how far it can correct. At 4 cm the method succeeds more often
    than at 2.5 cm on both engines (seeds 100–102, never a study seed; variance gate, 50
    episodes: 0.80 / 0.84 on PyBullet / SAPIEN against 0.60 / 0.38, every seed ≥ 0.70); at 1 and
    1.5 cm almost no training episode inserts (``results/README.md``, "Residual SAC
    learner")."""
    residual_rotation_scale: float = 0.02
    """Largest residual rotation-vector component, radians (0.02 rad ≈ 1.1°; see
    ``resbench.baselines.residual.promp_composition`` for why not more)."""
    last_action_feature: bool = True
    """Give the residual its previous action u_{t−1} as a feature (see
    ``resbench.baselines.residual.promp_composition``: it lets the residual hold a correction,
    like an integral term)."""
    residual_axes: Literal["pose", "position", "lateral"] = "position"
    """Which components of the residual the learner acts on (its action has that many
    dimensions; the others stay 0): ``pose``, all six (Δp, Δω); ``position``, the translation Δp
    (3); ``lateral``, Δp's x and y in the target frame (2), the components the scripted integral
    residual corrects (``experiments/scripted_residual.py``, 70–80 % on the variance gate, so
    the task does not need a vertical residual).
    ``position`` by default: the controller tracks the orientation within ≈ 0.5° and the
    clearance is lateral, so the rotation components add exploration noise (tilt that jams the
    block) and nothing the task needs. On seeds 100–102 (never a study seed; variance gate, 50
    episodes, γ 0.9, the moving-average actor) it scores level with ``pose`` (mean 0.60 / 0.38
    on PyBullet / SAPIEN against 0.60 / 0.35) and its training episodes insert almost twice as
    often (104 of 300 against 58); ``lateral`` scores lower (0.21 / 0.11): the learner's
    successes lean on its vertical exploration, although the physics needs no vertical
    component (``results/README.md``, "Residual SAC learner")."""
    residual_mode: Literal["absolute", "incremental"] = "absolute"
    """``absolute``: the learner's action u_t is the residual. ``incremental``: it is a change,
    u_t = clip(u_{t−1} + ``residual_increment`` · a_t, ±1)
    (``resbench.baselines.residual.promp_composition``, "Incremental residual"): the integral
    term by construction. Needs ``last_action_feature``."""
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
    seeds 100–102 (not the study's; variance gate, PyBullet, 50 episodes) ratios 1 / 2 / 4 give
    0.22 / 0.24 / 0.09 IQM success, so 1 matches 2 at half the gradient steps (``results/
    README.md``, "Residual SAC learner settings")."""
    train_freq: int = 1
    """Decisions between two updates."""
    tau: float = 0.005
    """Polyak coefficient of the target critics."""
    gamma: float = 0.9
    """Discount per base (10 Hz) step; a decision spanning k steps bootstraps with γᵏ. 0.9: a
    horizon of ≈ 10 steps (1 s); a shorter horizon regularises a critic fitted from little data
    (Jiang et al. 2015, Amit et al. 2020). Together with ``test_actor = "ema"`` it averages 0.60
    (PyBullet) and 0.35 (SAPIEN) on seeds 100–102 (never a study seed; variance gate, 50
    episodes) against 0.27 and 0.35 for SB3's 0.99 with the last actor (``results/README.md``,
    "Residual SAC learner")."""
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
    still depends on its reset seed alone (``resbench.baselines.sac.actors.sampled_actor``);
    ``mean``, the actor's squashed mean action (SB3's deterministic ``predict``, the usual choice
    elsewhere, and how a policy saved without this field is scored). Training is the same either
    way. ``sample`` because on seeds 100–102 (never a study seed) the sampled action beats the
    mean in 12 of 15 trained PyBullet policies and on 3 of 3 SAPIEN seeds (``results/README.md``,
    "Residual SAC learner")."""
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
    by default (with ``gamma = 0.9``, see there): on seeds 100–102 the average scores higher
    than the last actor of the same training in 9 of 12 runs (both engines, γ 0.99 and 0.9), and
    ``best-window`` no higher (0.26 against 0.27 on PyBullet). On the block-insertion study's
    seeds the gain is small: over its 30 trained runs the average scores higher than the last
    actor on 16, lower on 11 (+0.016 on average; ``results/README.md``)."""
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
