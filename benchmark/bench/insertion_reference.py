"""Block insertion's reference controller for ``benchmark bench solver-iterations``: the task has
no scripted teacher (its demonstrations are kinematic, ``generate_demos``), so the rule's
teacher half runs this instead — the ProMP of the demonstrations with a hand-written integral
residual, no learning (``experiments/scripted_residual.py``'s controller, which inserts on about
70 % of episodes and so has outcomes a solver change can move).

From the variance gate's opening step (60 of 120) on, the residual integrates the tip's lateral
error to the nominal set-point, u ← clip(u − k · (p_tip − p_nom)_xy, ±2.5 cm), k = 0.5, and adds
it to the ProMP's set-point. The ProMP is fitted once, to 20 scripted demonstrations (seed 0) of
the default task. It has the ``Teacher`` interface (one strategy).
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from resbench.tasks.demos.teacher import Teacher

GAIN = 0.5
"""Integral gain k per policy step."""
START = 60
"""First corrected policy step (the variance gate's opening)."""
LIMIT = 0.025
"""Bound of the integral term per lateral axis (m)."""
DEMOS = 20
"""Scripted demonstrations the ProMP is fitted to (seed 0, default task)."""


class ScriptedInsertion(Teacher):
    """ProMP set-points plus the integral residual of the module docstring."""

    strategies: ClassVar[tuple[str, ...]] = ("integral",)
    _promp = None

    def __init__(self, task):
        from resbench.baselines.priors.nominal import NominalPolicy
        self.task = task
        self.nominal = NominalPolicy(self._fitted(), task.max_episode_steps)
        self.poses: np.ndarray | None = None
        self.u = np.zeros(3)

    @classmethod
    def _fitted(cls):
        if cls._promp is None:
            from resbench.baselines.priors.promp import ProMP
            from resbench.tasks.block_insertion import BlockInsertionConfig
            from resbench.tasks.demos.block_insertion import generate_demos
            cls._promp = ProMP.fit(list(generate_demos(BlockInsertionConfig(), DEMOS, 0)))
        return cls._promp

    def reset(self, env, strategy: str, rng: np.random.Generator) -> None:
        self.poses = self.nominal.reset(env.task.observe(env.engine, 0))
        self.u = np.zeros(3)

    def act(self, env, step: int) -> np.ndarray:
        a = self.poses[step].copy()
        if step >= START:
            obs = env.task.observe(env.engine, step)
            err = obs[:3] - self.poses[step - 1][:3]
            self.u[:2] = np.clip(self.u[:2] - GAIN * err[:2], -LIMIT, LIMIT)
            a[:3] += self.u
        return a


def make_teacher(task) -> ScriptedInsertion:
    return ScriptedInsertion(task)
