"""What every method gets and gives: the run context in, episode outcomes and a curve out.

Methods see the task only through the gymnasium API (``ctx.make_env()``) and the task's public
demonstration data (``ctx.demos(n, seed)``); they never import an engine.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, ClassVar

import gymnasium as gym
import numpy as np

from resbench.tasks.geometry import Pose


@dataclass(frozen=True)
class EpisodeOutcome:
    """The result of one evaluation episode."""

    index: int
    """Position in the evaluation set."""
    seed: int
    """Seed passed to ``env.reset`` (fixes the start state)."""
    success: bool
    """Task success at the episode's last step."""
    ret: float
    """Undiscounted return."""
    final_pos_error_mm: float
    """Tip distance to the goal at the end (mm)."""
    final_ori_error_deg: float
    """Orientation error at the end (deg)."""
    length: int
    """Policy steps."""
    metrics: dict = field(default_factory=dict)
    """Task-specific final metrics from the last step's info (e.g. ``depth_mm``, ``lateral_mm``)."""

    def to_record(self) -> dict:
        return {"index": self.index, "seed": self.seed, "success": self.success,
                "return": self.ret, "final_pos_error_mm": self.final_pos_error_mm,
                "final_ori_error_deg": self.final_ori_error_deg, "length": self.length,
                **{f"final_{k}": v for k, v in self.metrics.items()}}


@dataclass
class MethodResult:
    """What a method returns to the runner."""

    episodes: list[EpisodeOutcome]
    """Final evaluation episodes."""
    curve: list[dict] = field(default_factory=list)
    """Learning curve: ``{"train_episodes", "success_rate", "eval_episodes", ...}`` points."""
    extra: dict = field(default_factory=dict)
    """Method-specific diagnostics (JSON-ready), stored in the record."""
    policy: Callable[[np.ndarray, int], np.ndarray] | None = None
    """The final policy ``policy(obs, step) -> action`` (not stored; used to record a video)."""


@dataclass
class RunContext:
    """Everything a method may use, built by the runner."""

    make_env: Callable[[], gym.Env]
    """Builds a fresh env of the cell's task and engine."""
    demos: Callable[[int, int], np.ndarray]
    """``demos(n, seed)`` → (n, T+1, 7) demonstrations of the task (cached)."""
    seed: int
    """The cell's root seed."""
    episodes: int
    """Evaluation episodes (non-learning methods) or training episodes (learners)."""
    max_episode_steps: int
    """Policy steps per episode of the task."""
    work_dir: Path | None = None
    """Where a method may keep checkpoints to resume from (None: no checkpoints)."""
    progress: Callable[[int, int, str], None] = lambda done, total, msg: None
    """``progress(done, total, message)`` for the CLI's progress display."""

    def seeds(self, stream: int, n: int) -> list[int]:
        """``n`` episode seeds of a named stream (0 = training, 1 = evaluation), derived from
        the root seed with ``np.random.SeedSequence``; different streams are disjoint sets."""
        state = np.random.SeedSequence([self.seed, stream]).generate_state(n, dtype=np.uint32)
        return [int(s) for s in state]


class Method(ABC):
    """A named, documented configuration of a baseline."""

    config_class: ClassVar[type]

    def __init__(self, config: Any):
        if not isinstance(config, self.config_class):
            raise TypeError(f"{type(self).__name__} needs a {self.config_class.__name__}")
        self.config = config

    @abstractmethod
    def run(self, ctx: RunContext) -> MethodResult: ...


def start_pose(obs: np.ndarray) -> Pose:
    """The tip pose (target frame) in an object-centric observation ``[p(3), q(4), ...]``."""
    return Pose(np.asarray(obs[:3], dtype=float), np.asarray(obs[3:7], dtype=float))


def rollout(env: gym.Env, policy: Callable[[np.ndarray, int], np.ndarray], seed: int,
            index: int) -> EpisodeOutcome:
    """Run one episode of ``policy(obs, step) -> action`` from ``env.reset(seed=seed)``."""
    obs, info = env.reset(seed=seed)
    ret, steps = 0.0, 0
    done = False
    while not done:
        obs, r, terminated, truncated, info = env.step(policy(obs, steps))
        ret += r
        steps += 1
        done = terminated or truncated
    return EpisodeOutcome(index=index, seed=seed, success=bool(info["success"]), ret=float(ret),
                          final_pos_error_mm=float(info["pos_error_mm"]),
                          final_ori_error_deg=float(info["ori_error_deg"]), length=steps,
                          metrics=final_metrics(info))


_STANDARD_INFO = {"success", "fail", "pos_error_mm", "ori_error_deg"}


def final_metrics(info: dict) -> dict:
    """The numeric entries of a task's info beyond the standard ones, as JSON-ready floats."""
    return {k: float(v) for k, v in info.items()
            if k not in _STANDARD_INFO and isinstance(v, (int, float, np.floating))
            and not isinstance(v, bool)}
