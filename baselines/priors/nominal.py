"""``promp``: execute the ProMP's nominal trajectory, conditioned on the episode's start.

At reset the object-centric ProMP fitted to the task's demonstrations is conditioned on the
observed start pose (phase 0); at policy step k the action is the conditioned mean pose at phase
(k + 1) / T — the set-point the controller should reach by the end of that step. No learning: the
gap between this and success is what a residual has to close.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from resbench.baselines.base import Method, RunContext, Trained
from resbench.baselines.priors.promp import ProMP, ProMPConfig


@dataclass(frozen=True)
class DemoConfig:
    """Which demonstrations the ProMP is fitted to."""

    n: int = 20
    """Number of demonstrations."""
    seed: int = 0
    """Seed of the demonstration set (fixed: the benchmark's demonstrations are shared by all
    cells and methods, like a recorded dataset)."""

    def __post_init__(self) -> None:
        if not 2 <= self.n <= 10_000:
            raise ValueError(f"demos.n = {self.n} must be in [2, 10000] (a ProMP needs at least "
                             f"two demonstrations)")
        if not 0 <= self.seed < 2 ** 32:
            raise ValueError(f"demos.seed = {self.seed} must be in [0, 2^32)")


@dataclass(frozen=True)
class PrompMethodConfig:
    """Configuration of the ``promp`` method."""

    demos: DemoConfig = field(default_factory=DemoConfig)
    """Demonstration set."""
    promp: ProMPConfig = field(default_factory=ProMPConfig)
    """ProMP hyper-parameters."""


def fit_promp(ctx: RunContext, demos: DemoConfig, config: ProMPConfig) -> ProMP:
    """The task's ProMP: fitted to ``demos.n`` demonstrations drawn with ``demos.seed``."""
    return ProMP.fit(list(ctx.demos(demos.n, demos.seed)), config)


class NominalPolicy:
    """``policy(obs, step)``: the ProMP's conditioned mean pose at phase (step + 1) / T."""

    def __init__(self, promp: ProMP, n_steps: int):
        self.promp = promp
        self.n_steps = n_steps
        self._poses: np.ndarray | None = None

    def reset(self, obs: np.ndarray) -> np.ndarray:
        """Condition on the start pose in ``obs``; returns the (T, 7) nominal set-points."""
        cond = self.promp.condition(0.0, np.asarray(obs[:7], dtype=float))
        phases = np.arange(1, self.n_steps + 1) / self.n_steps
        self._poses = cond.mean_poses(phases)
        return self._poses

    def __call__(self, obs: np.ndarray, step: int) -> np.ndarray:
        if step == 0:
            self.reset(obs)
        return self._poses[min(step, self.n_steps - 1)]


class PrompMethod(Method):
    """``promp``: no training; the policy is the conditioned ProMP mean."""

    config_class = PrompMethodConfig

    def train(self, ctx: RunContext) -> Trained:
        promp = fit_promp(ctx, self.config.demos, self.config.promp)
        return Trained(policy=NominalPolicy(promp, ctx.max_episode_steps))
