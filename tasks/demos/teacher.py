"""Scripted teachers: privileged demonstrators of the dexterous tasks.

A teacher reads the simulator's state (object poses, the lever's angle: privileged, beyond the
policy's observation) through its env's task and engine, and gives the joint-position-target
action of every step. Its demonstrations have controllable quality:

- **noise**: Gaussian noise of a given std added to every demonstrated action, in the action's
  own units (rad for finger and wrist-rotation targets, m for wrist-position targets), drawn
  from the collector's seeded generator; the *noisy* action is what the env executes and what
  the dataset records;
- **multimodality**: each teacher has several named strategies (grasp types, approach
  directions, speed profiles); the collector samples one per episode and records it.

The collector (``resbench.tasks.demos.collect``) owns the loop; a teacher only plans and acts.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import ClassVar

import numpy as np


class Teacher(ABC):
    """A scripted demonstrator for one task (one instance per env)."""

    strategies: ClassVar[tuple[str, ...]]
    """Names of the teacher's strategies; the collector samples one per episode."""

    @abstractmethod
    def reset(self, env, strategy: str, rng: np.random.Generator) -> None:
        """Plan the episode that ``env`` (a ``resbench.tasks.env.TaskEnv``) has just been reset
        to, with ``strategy`` (one of :attr:`strategies`); every random draw comes from ``rng``
        (e.g. a speed profile's jitter)."""

    @abstractmethod
    def act(self, env, step: int) -> np.ndarray:
        """The noise-free action for policy step ``step`` (0 right after the reset), shaped like
        ``env.action_space``."""


class AllegroTeacher(Teacher, ABC):
    """A teacher whose contact offsets and finger synergies are the Allegro hand's."""

    def __init__(self, task):
        if task.config.hand != "allegro":
            raise ValueError(f"{type(self).__name__} is written for the Allegro hand, not "
                             f"{task.config.hand!r} (its contact offsets and finger synergies "
                             "are the Allegro's)")
        self.task = task
        self.q_prev: np.ndarray | None = None
        """The last wrist targets (the reference of the next Euler-angle solution)."""


def smoothstep(s: float) -> float:
    """``3 s² − 2 s³`` on ``s`` clipped to [0, 1]: 0 → 1 with zero slope at both ends."""
    s = min(1.0, max(0.0, s))
    return s * s * (3 - 2 * s)


def check_strategy(teacher: Teacher, strategy: str) -> str:
    """``strategy`` if the teacher has it, else a ValueError naming the valid ones."""
    if strategy not in teacher.strategies:
        raise ValueError(f"{type(teacher).__name__} has no strategy {strategy!r}; its strategies "
                         f"are {', '.join(teacher.strategies)}")
    return strategy
