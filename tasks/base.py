"""The task hooks (like ManiSkill3's tasks): the generic env owns the step order, a task fills in
``build``, ``initialize_episode``, ``apply_action``, ``control``, ``observe``, ``evaluate`` and
``reward``. Tasks talk to physics only through ``resbench.tasks.sim.Engine``.

Step order of ``resbench.tasks.env.TaskEnv`` (one policy step)::

    apply_action(engine, action)            # 10 Hz: set-point for the controller
    run_substeps(engine, substeps):         # 1 kHz, by default repeat substeps times:
        control(engine)                     #   read joints, compute and write torques
        engine.step()
    info = evaluate(engine)                 # success / fail / metrics
    reward(engine, info), observe(engine)
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np

from resbench.tasks.sim.base import Camera, Engine


@dataclass(frozen=True)
class RatedConfig:
    """Base of a task config that gives its rates and its episode in seconds: the fields
    ``policy_hz``, ``physics_hz`` (a multiple of it) and ``episode_seconds`` are the config's
    own; the episode length in policy steps is derived here, once, for every task. The physics
    settings every task shares are fields here: part of the task's definition (its spec), passed
    to the engine when the env builds it."""

    sapien_solver_iterations: int = 0
    """SAPIEN (PhysX) position iterations of the constraint solver on every body and
    articulation (1–255); 0 = the engine's default, 20 (velocity iterations stay 1). Fewer
    iterations step faster and converge contacts and joints less."""
    pybullet_solver_iterations: int = 0
    """PyBullet's ``numSolverIterations`` (1–255); 0 = the engine's default, 50."""

    def __post_init__(self):
        for name in ("sapien_solver_iterations", "pybullet_solver_iterations"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or not 0 <= v <= 255:
                raise ValueError(f"{name} = {v!r} must be an integer in [0, 255] (0 = the "
                                 f"engine's default)")

    def solver_iterations_for(self, engine: str) -> int | None:
        """The solver iterations an env of this config builds ``engine`` with (None: the
        engine's default)."""
        value = {"sapien": self.sapien_solver_iterations,
                 "pybullet": self.pybullet_solver_iterations}.get(engine, 0)
        return value or None

    @property
    def episode_steps(self) -> int:
        """Policy steps per episode: ``episode_seconds × policy_hz``, rounded. The one episode
        length of a resolved task config: the env truncates there, and the runner, evaluation
        and the learners' checkpoints read it from the config (no task needs to be built)."""
        return int(round(self.episode_seconds * self.policy_hz))


class Task(ABC):
    """One task: a scene, its randomisation, observations, reward and success conditions."""

    config_class: ClassVar[type]
    """Dataclass of the task's configuration (defaults = the benchmark's settings). It has
    ``episode_steps``, the policy steps per episode (a field, or derived: ``RatedConfig``)."""

    def __init__(self, config: Any):
        if not isinstance(config, self.config_class):
            raise TypeError(f"{type(self).__name__} needs a {self.config_class.__name__}, "
                            f"got {type(config).__name__}")
        self.config = config

    # -- description --------------------------------------------------------------------------
    @property
    @abstractmethod
    def observation_space(self) -> gym.spaces.Box: ...

    @property
    @abstractmethod
    def action_space(self) -> gym.spaces.Box: ...

    @property
    @abstractmethod
    def control_substeps(self) -> int:
        """Physics steps per policy step (100 at 1 kHz physics and 10 Hz actions)."""

    @property
    @abstractmethod
    def physics_dt(self) -> float:
        """Physics (and low-level control) time step, seconds."""

    @property
    def max_episode_steps(self) -> int:
        """Policy steps per episode: the config's ``episode_steps``."""
        return self.config.episode_steps

    physics_solver: ClassVar[str | None] = None
    """Constraint solver the task's engine is created with (``resbench.tasks.sim.SOLVERS``);
    None = each engine's default."""

    def solver_iterations_for(self, engine: str) -> int | None:
        """The constraint solver's iterations the task's engine ``engine`` is created with
        (None = the engine's default; a ``RatedConfig`` sets them per engine)."""
        return None

    hold_obs_indices: tuple[int, ...] | None = None
    """Observation entries that, taken as an action, hold the robot where it is (its observed
    joint positions for joint-position-target actions), one per action entry; None when the
    task has no such action (e.g. block insertion's pose set-points). Imitation priors fit
    actions relative to it (``resbench.baselines.priors.bc_policy``)."""

    def cameras(self) -> dict[str, Camera]:
        """Named cameras for ``render``."""
        return {}

    def camera_focus(self, engine: Engine) -> list[np.ndarray]:
        """World points (m) that a rendered frame keeps in view — the hand and the object the
        task is about — so a video follows them (``Camera.framing``); empty (the default): the
        camera stays where ``cameras`` puts it."""
        return []

    # -- hooks --------------------------------------------------------------------------------
    @abstractmethod
    def build(self, engine: Engine) -> None:
        """Load the scene's robots and objects into a fresh engine (once per env)."""

    @abstractmethod
    def initialize_episode(self, engine: Engine, rng: np.random.Generator) -> None:
        """Place everything for a new episode; every random draw comes from ``rng``."""

    @abstractmethod
    def apply_action(self, engine: Engine, action: np.ndarray) -> None:
        """Turn a policy action into the low-level controller's set-point (policy rate)."""

    @abstractmethod
    def control(self, engine: Engine) -> None:
        """One low-level control update before a physics step (1 kHz): the hot path."""

    def run_substeps(self, engine: Engine, n: int) -> None:
        """``n`` physics steps of one policy step, each ``control(engine)`` then
        ``engine.step(1)``; a task may run the same loop faster (with the same result)."""
        control, step = self.control, engine.step
        for _ in range(n):
            control(engine)
            step(1)

    @abstractmethod
    def observe(self, engine: Engine, step: int) -> np.ndarray:
        """Observation after ``step`` policy steps of the episode."""

    @abstractmethod
    def evaluate(self, engine: Engine, step: int) -> dict:
        """``{"success": bool, "fail": bool, ...metrics}`` after ``step`` policy steps.

        An optional bool ``"success_possible"`` says whether the episode can still succeed
        (False once a per-step bound of the success condition was broken, e.g. a tracking
        tolerance; absent means no such bound): a learner may end its training episodes there
        (``resbench.baselines.envs.batch.EnvBatch``'s ``end_lost``); evaluation never does.

        Numeric entries are the task's metrics (records keep those of the last step); entries
        whose key starts with ``_`` are private values for the task's own ``reward`` and are
        not recorded."""

    @abstractmethod
    def reward(self, engine: Engine, info: dict) -> float:
        """Dense reward from the state just evaluated."""


class RatedTask(Task):
    """A task whose config gives its rates (a ``RatedConfig``): ``policy_hz`` and ``physics_hz``
    (a multiple of it); the timing properties come from them."""

    @property
    def control_substeps(self) -> int:
        return int(round(self.config.physics_hz / self.config.policy_hz))

    def solver_iterations_for(self, engine: str) -> int | None:
        return self.config.solver_iterations_for(engine)

    @property
    def physics_dt(self) -> float:
        return 1.0 / self.config.physics_hz
