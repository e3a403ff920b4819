"""What every floating-hand task shares: the hand, joint-position-target actions, the rates.

A hand task's config is a ``HandTaskConfig`` (a ``RatedConfig``: ``policy_hz``, ``physics_hz``,
``episode_seconds``, hence ``episode_steps``; and the perturbation fields every hand task has,
``finger_drive_scale`` and ``object_position_noise``) with a ``hand``; the task gives its mount
frame and the size of its observation beyond the hand's joint positions and velocities (which
come first, so ``hold_obs_indices`` — the observed positions of the action's joints — is the
same for every hand task). The engines' joint drives do the low-level control, so there is
nothing to do at the physics rate.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import gymnasium as gym
import numpy as np

from resbench.tasks.base import RatedConfig, RatedTask
from resbench.tasks.observation_noise import PositionNoise, check_noise_std
from resbench.tasks.geometry import Pose
from resbench.tasks.robots import make_robot
from resbench.tasks.robots.hand import HandRobot
from resbench.tasks.sim.base import Engine


@dataclass(frozen=True)
class HandTaskConfig(RatedConfig):
    """What every hand task's config has beyond its rates: perturbations of the robustness
    study (``resbench.studies.perturbations``), each at a default that leaves the task as it
    was before the field existed."""

    finger_drive_scale: float = 1.0
    """Factor on the finger joints' drive stiffness and damping (``HandRobot``; the wrist's and
    the torque limits stay the hand's). 1 (default): the hand spec's gains."""
    object_position_noise: float = 0.0
    """Std (m, per axis) of white Gaussian noise on the manipulated object's observed position,
    drawn at every observation from the episode's seed stream
    (``resbench.tasks.observation_noise``); every observation entry computed from the object's
    position reads the noisy one, success and reward the true one. 0 (default): exact."""

    def __post_init__(self):
        super().__post_init__()
        s = self.finger_drive_scale
        if isinstance(s, bool) or not isinstance(s, (int, float)) or not np.isfinite(s) \
                or not s > 0:
            raise ValueError(f"finger_drive_scale = {s!r} must be a finite number > 0 "
                             f"(1 = the hand's own gains)")
        check_noise_std("object_position_noise", self.object_position_noise)


def check_hand_config(cfg, ranges: tuple[str, ...]) -> None:
    """The checks every hand task's config shares (call from ``__post_init__``): each field of
    ``ranges`` is ``[low, high]`` with ``low <= high``; ``physics_hz`` is a multiple of
    ``policy_hz``; an episode has at least 2 policy steps."""
    for name in ranges:
        lo, hi = getattr(cfg, name)
        if not lo <= hi:
            raise ValueError(f"{name} = [{lo}, {hi}] must be a range with low <= high")
    ratio = cfg.physics_hz / cfg.policy_hz
    if abs(ratio - round(ratio)) > 1e-9:
        raise ValueError("physics_hz must be a multiple of policy_hz")
    if cfg.episode_seconds * cfg.policy_hz < 2:
        raise ValueError("an episode needs at least 2 policy steps")


class HandTask(RatedTask):
    """Base of the dexterous-hand tasks (see the module docstring)."""

    mount: ClassVar[Pose] = Pose.identity()
    """World pose of the hand's mount frame (the wrist targets' frame)."""
    obs_extra: ClassVar[int]
    """Observation entries after the hand's joint positions and velocities."""

    def __init__(self, config):
        super().__init__(config)
        c = config
        self.robot: HandRobot = make_robot(c.hand, mount=self.mount,
                                           finger_drive_scale=c.finger_drive_scale)
        # the object's observed-position noise: each task starts it in initialize_episode and
        # applies it where its observe reads the object's position
        self.position_noise = PositionNoise(c.object_position_noise)
        self._n_steps = c.episode_steps
        self._low, self._high = self.robot.action_limits()
        self.hold_obs_indices = self.robot.hold_q_indices   # the observation starts with q

    @property
    def observation_space(self):
        n = 2 * self.robot.n_joints + self.obs_extra
        return gym.spaces.Box(-np.inf, np.inf, shape=(n,), dtype=np.float32)

    @property
    def action_space(self):
        return gym.spaces.Box(self._low.astype(np.float32), self._high.astype(np.float32),
                              dtype=np.float32)

    def apply_action(self, engine: Engine, action: np.ndarray) -> None:
        self.robot.apply(engine, np.clip(action, self._low, self._high))

    def control(self, engine: Engine) -> None:
        """Nothing at the physics rate: the engines' drives do the work."""

    def wrist_position(self, engine: Engine) -> np.ndarray:
        """World position of the palm (for demonstration datasets)."""
        return self.robot.wrist_pose(engine).p

    def camera_focus(self, engine: Engine) -> list[np.ndarray]:
        """The palm and the task's object points (``object_points``): a video follows the
        hand and what it handles."""
        return [self.wrist_position(engine), *self.object_points(engine)]

    def object_points(self, engine: Engine) -> list[np.ndarray]:
        """World points (m) of what the task is about (the object, its goal), kept in view
        with the palm by a rendered frame."""
        return []
