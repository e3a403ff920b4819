"""A tiny task with a scripted teacher, for the collector and BC tests (the hand tasks are big).

``toy-reach-v1`` (registered by the ``toy_reach_registered`` context manager only, never in
the real registry):

**Task description.** A planar two-joint arm (two light links on vertical axes, so gravity does
not load the joints) must bring both joints to a goal configuration. Actions are the joints'
drive position targets at 10 Hz (``engine.set_joint_drives`` / ``set_joint_drive_targets``,
24 physics steps of 1/240 s per action); an episode has ``episode_steps`` actions.

**Randomizations.** Goal q* ~ U(``goal_low``, ``goal_high``)² rad; start q0 ~ U(−0.2, 0.2)² rad,
at rest.

**Observations** (4,): q (2, rad), q* (2, rad).

**Success conditions.** max_j |q_j − q*_j| < ``success_tol`` rad (read at the last step).

The teacher (``ToyReachTeacher``, privileged: it reads the goal from the task) is a
proportional feedback law, ``a_t = q_t + k (q* − q_t)``, with a gain k ∈ [0.4, 0.7] drawn from
its plan rng (the speed jitter), and two strategies: ``direct`` (both joints at once) and
``sequential`` (joint 2 waits until joint 1 is within 0.3 rad of its goal). The observation
deliberately holds no velocity and no phase: with them, BC fits the demonstrations by the
shortcuts "keep the current velocity" and "stop at this phase" (which the teacher's rollouts
cannot tell apart from its feedback) and stalls short of the goal; with (q, q*) only, the
feedback law is the one thing to learn.
"""

from __future__ import annotations

import contextlib
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

import gymnasium as gym
import numpy as np

from resbench.tasks.base import Task
from resbench.tasks.demos.teacher import Teacher
from resbench.tasks.geometry import Pose
from resbench.tasks.registry import TaskSpec, registry

ARM = "arm"
TWO_LINK = """<robot name="two">
 <link name="base"><inertial><mass value="1"/>
  <inertia ixx="1e-3" iyy="1e-3" izz="1e-3" ixy="0" ixz="0" iyz="0"/></inertial></link>
 <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/>
  <origin xyz="0 0 0.1"/><axis xyz="0 0 1"/>
  <limit lower="-3" upper="3" effort="100" velocity="100"/></joint>
 <link name="l1"><inertial><origin xyz="0.05 0 0"/><mass value="0.05"/>
  <inertia ixx="1e-5" iyy="1e-5" izz="1e-5" ixy="0" ixz="0" iyz="0"/></inertial></link>
 <joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/>
  <origin xyz="0.1 0 0"/><axis xyz="0 0 1"/>
  <limit lower="-3" upper="3" effort="100" velocity="100"/></joint>
 <link name="l2"><inertial><origin xyz="0.05 0 0"/><mass value="0.03"/>
  <inertia ixx="1e-5" iyy="1e-5" izz="1e-5" ixy="0" ixz="0" iyz="0"/></inertial></link>
</robot>
"""
"""Two light finger-like links on vertical axes (gravity does not load the joints); also the
plant of ``test_drives.py``."""


@dataclass(frozen=True)
class ToyReachConfig:
    """Configuration of ``toy-reach``."""

    episode_steps: int = 20
    """Policy steps per episode."""
    goal_low: float = -1.0
    """Lower bound of each goal joint angle, rad."""
    goal_high: float = 1.0
    """Upper bound of each goal joint angle, rad."""
    success_tol: float = 0.1
    """Largest joint error of a success, rad (a tenth of the goal range's half-width: a policy
    that ignores the goal succeeds by chance in ~1 % of the episodes)."""
    kp: float = 1.0
    """Drive stiffness, N·m/rad."""
    kd: float = 0.06
    """Drive damping, N·m·s/rad."""

    def __post_init__(self) -> None:
        if self.episode_steps < 1:
            raise ValueError(f"episode_steps = {self.episode_steps} must be >= 1")
        if not self.goal_low < self.goal_high:
            raise ValueError("goal_low must be < goal_high")


class ToyReachTask(Task):
    """The two-joint reach of the module docstring."""

    config_class = ToyReachConfig
    hold_obs_indices = (0, 1)   # the observed q: the targets that hold the arm still

    def __init__(self, config: ToyReachConfig):
        super().__init__(config)
        self.goal = np.zeros(2)

    @property
    def observation_space(self):
        return gym.spaces.Box(-np.inf, np.inf, (4,), np.float64)

    @property
    def action_space(self):
        return gym.spaces.Box(-3.0, 3.0, (2,), np.float64)

    @property
    def control_substeps(self) -> int:
        return 24

    @property
    def physics_dt(self) -> float:
        return 1.0 / 240.0

    def build(self, engine) -> None:
        tmp = Path(tempfile.mkdtemp(prefix="toy-reach-"))
        try:
            (tmp / "two.urdf").write_text(TWO_LINK)
            engine.load_urdf(ARM, tmp / "two.urdf", Pose.identity())
        finally:
            shutil.rmtree(tmp)
        engine.set_joint_drives(ARM, self.config.kp, self.config.kd, force_limit=10.0)

    def initialize_episode(self, engine, rng: np.random.Generator) -> None:
        c = self.config
        self.goal = rng.uniform(c.goal_low, c.goal_high, 2)
        q0 = rng.uniform(-0.2, 0.2, 2)
        engine.set_joint_state(ARM, q0, np.zeros(2))
        engine.set_joint_drive_targets(ARM, q0)

    def apply_action(self, engine, action: np.ndarray) -> None:
        engine.set_joint_drive_targets(ARM, action)

    def control(self, engine) -> None:
        pass

    def observe(self, engine, step: int) -> np.ndarray:
        return np.concatenate([engine.get_joint_state(ARM)[0], self.goal])

    def evaluate(self, engine, step: int) -> dict:
        q, _ = engine.get_joint_state(ARM)
        err = float(np.max(np.abs(q - self.goal)))
        return {"success": err < self.config.success_tol, "fail": not np.isfinite(err),
                "joint_error": err}

    def reward(self, engine, info: dict) -> float:
        return -info["joint_error"]

    def wrist_position(self, engine) -> np.ndarray:
        """The outer link's frame origin, world frame, m."""
        return engine.get_link_pose(ARM, "l2").p


class ToyReachNoWrist(ToyReachTask):
    """The toy task without the wrist hook (the collector must refuse it)."""

    wrist_position = None


class ToyReachTeacher(Teacher):
    """Proportional feedback to the goal (module docstring): ``a = q + k (q* − q)``, joint 2
    held first under ``sequential``."""

    strategies = ("direct", "sequential")
    NEAR = 0.3
    """``sequential`` moves joint 2 once joint 1 is this close to its goal, rad."""

    def __init__(self, task: ToyReachTask):
        self.task = task
        self.gain, self.strategy = 0.5, "direct"

    def reset(self, env, strategy: str, rng: np.random.Generator) -> None:
        if strategy not in self.strategies:
            raise ValueError(f"unknown strategy {strategy!r}")
        self.strategy = strategy
        self.gain = float(rng.uniform(0.4, 0.7))     # the plan's speed jitter

    def act(self, env, step: int) -> np.ndarray:
        q = env.engine.get_joint_state(ARM)[0]
        move = self.gain * (self.task.goal - q)
        if self.strategy == "sequential" and abs(self.task.goal[0] - q[0]) > self.NEAR:
            move[1] = 0.0
        return q + move


def make_teacher(task: ToyReachTask) -> ToyReachTeacher:
    return ToyReachTeacher(task)


SPEC = TaskSpec(
    id="toy-reach-v1", entry_point="toy_reach:ToyReachTask", engines=("pybullet", "sapien"),
    summary="two-joint arm reaches a random joint goal (test task)",
    action_summary="(2,) joint drive targets, rad, 10 Hz",
    observation_summary="(4,) q, goal", max_episode_steps=20,
    teacher_entry_point="toy_reach:make_teacher")
NO_WRIST = TaskSpec(
    id="toy-reach-nowrist-v1", entry_point="toy_reach:ToyReachNoWrist", engines=("pybullet",),
    summary="toy-reach without a wrist hook (test task)", action_summary="as toy-reach",
    observation_summary="as toy-reach", max_episode_steps=20,
    teacher_entry_point="toy_reach:make_teacher")


@contextlib.contextmanager
def toy_reach_registered() -> Iterator[TaskSpec]:
    """``toy-reach-v1`` (and ``toy-reach-nowrist-v1``) in the task registry for the block."""
    specs = (SPEC, NO_WRIST)
    for s in specs:
        assert s.id not in registry, f"{s.id} is already registered"
        registry[s.id] = s
    try:
        yield SPEC
    finally:
        for s in specs:
            registry.pop(s.id, None)
