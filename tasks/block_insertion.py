"""Block insertion with a 7-DoF Franka Panda under low-gain Cartesian impedance control.

**Task description.** The Panda holds a square block (rigidly grasped: the block is a link of the
robot, fixed to the hand) and must insert it into the square hole of a target block that stands
on the table. Actions are Cartesian pose set-points at 10 Hz, expressed in the target block's
frame; between two actions the env runs 100 steps of 1 kHz torque control (Cartesian impedance,
``resbench.tasks.control.impedance``) and physics. The controller's model does not know the
block's 0.5 kg nor the joints' friction, so with the benchmark's low gains a nominal trajectory
tracks with millimetre-to-centimetre error — the error a residual policy has to learn to correct.
The arm, its controller, the controller's model and the plant's joint friction are one robot
object, ``make_robot("panda")`` (:class:`resbench.tasks.robots.panda.PandaRobot`).

Frames. The *target frame* has its origin at the centre of the hole's mouth (top face of the
target block), z up, x and y along the block's edges. The *tip frame* is the robot link
``held_block``: origin at the centre of the held block's bottom face, z pointing from the tip back
towards the hand (up when the block hangs straight down), x and y along the block's faces.
Inserted pose: tip at (0, 0, −depth), orientation ``q_goal = [1, 0, 0, 0]`` (wxyz: tip axes =
target axes).

**Randomizations** (every draw from the env's seeded generator):
- target block on the table: x ∈ ``target_x``, y ∈ ``target_y`` (m, robot base frame), yaw ∈
  ``target_yaw_deg`` about z;
- start pose of the arm: the tip position x ∈ ``start_x``, y ∈ ``start_y``, z ∈ ``start_z``,
  pointing down with yaw ∈ ``start_yaw_deg`` and tilt about a random horizontal axis up to
  ``start_tilt_deg``; the joint configuration is the model's IK solution from the ready posture.

**Observations** (14,), object-centric, all in the target frame: tip position (3, m), tip
orientation (4, wxyz), tip linear velocity (3, m/s), tip angular velocity (3, rad/s), episode
phase t / T (1). Exact by default; ``object_position_noise`` adds white noise to the tip
position (a perturbation of the robustness study).

**Actions** (7,): desired tip pose in the target frame, ``[x, y, z, qw, qx, qy, qz]`` (the
quaternion is normalised; a zero quaternion is an error).

**Reward** (dense, staged; tip position p in the target frame, m; l = ‖(p_x, p_y)‖ the lateral
error to the hole's axis; h = p_z + depth the height above the bottom of the hole; θ the geodesic
angle to q_goal, rad)::

    r = (1 − tanh(l / 0.01))          # stage 1: over the hole (sensitive at mm–cm: the clearance
                                      #          is 1 mm a side, the tracking error ~1 cm)
      + (1 − tanh(h / 0.04))          # stage 2: down into the hole (sensitive over its depth)
      + 0.5 (1 − tanh(θ / 0.1))       # stage 3: aligned (sensitive at a few degrees)
      + 1.0 · success                 # stage 4: inserted

The lateral and vertical terms are separate so that a block resting on the target's top face
1 cm off the axis earns clearly less than one right over the hole (with a single distance to the
inserted pose, the 4 cm of depth would mask the 1 cm that matters).

**Success conditions**: tip depth below the mouth ≥ ``success_depth_fraction`` × hole depth
(default 90 %) and lateral (xy) error ≤ ``success_lateral_tol`` (3 mm), at the episode's last
step. ``fail`` is raised only for a diverged simulation (non-finite state).

**Episode length**: ``episode_seconds`` = 12 s of robot time = 120 policy steps.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import gymnasium as gym
import numpy as np

from resbench.tasks.base import RatedConfig, RatedTask
from resbench.tasks.control.friction import JointFriction
from resbench.tasks.control.impedance import ImpedanceGains
from resbench.tasks.geometry import (
    Pose, quat_angle, quat_conj, quat_exp, quat_mul, quat_normalize, quat_rotate, yaw_quat)
from resbench.tasks.observation_noise import PositionNoise, check_noise_std
from resbench.tasks.robots import make_robot
from resbench.tasks.robots.panda import PANDA_READY, HeldBlock, PandaRobot
from resbench.tasks.sim.base import Camera, Engine

ROBOT = "panda"
TARGET = "target_block"
TIP = "held_block"
Q_GOAL = np.array([1.0, 0.0, 0.0, 0.0])
"""Tip orientation in the target frame when inserted (tip axes = target axes)."""


@dataclass(frozen=True)
class BlockInsertionConfig(RatedConfig):
    """Configuration of ``block-insertion``; the defaults are the benchmark's."""

    peg_half_size: tuple[float, float, float] = (0.015, 0.015, 0.04)
    """Half extents of the held block (m): 30 × 30 mm section, 80 mm long."""
    peg_mass: float = 0.5
    """Mass of the held block in the simulated plant (kg)."""
    peg_modelled_mass: float = 0.0
    """Mass of the held block in the controller's model (kg); 0 = the controller ignores it."""
    grasp_depth: float = 0.015
    """Length of the block held between the finger pads (m), see ``HeldBlock``."""
    clearance: float = 0.002
    """Total clearance of the hole: hole side − block side (m). Tight by default (2 mm)."""
    hole_depth: float = 0.04
    """Depth of the hole (m)."""
    target_half_width: float = 0.05
    """Half side of the target block's square footprint (m)."""
    floor_thickness: float = 0.01
    """Material under the hole (m)."""
    friction: float = 0.5
    """Friction coefficient of the blocks and the ground."""
    episode_seconds: float = 12.0
    """Robot time of one episode (s)."""
    policy_hz: float = 10.0
    """Rate of policy actions (Hz)."""
    physics_hz: float = 1000.0
    """Rate of the torque loop and of physics (Hz)."""
    gains: ImpedanceGains = field(default_factory=ImpedanceGains)
    """Impedance gains (default: the benchmark's low gains)."""
    joint_friction: JointFriction = field(default_factory=JointFriction)
    """Joint friction of the plant (not in the controller's model)."""
    target_x: tuple[float, float] = (0.50, 0.62)
    """Range of the target block's x (m)."""
    target_y: tuple[float, float] = (-0.12, 0.12)
    """Range of the target block's y (m)."""
    target_yaw_deg: tuple[float, float] = (-30.0, 30.0)
    """Range of the target block's yaw (deg)."""
    start_x: tuple[float, float] = (0.32, 0.45)
    """Range of the tip's start x (m)."""
    start_y: tuple[float, float] = (-0.20, 0.20)
    """Range of the tip's start y (m)."""
    start_z: tuple[float, float] = (0.22, 0.32)
    """Range of the tip's start height (m)."""
    start_yaw_deg: tuple[float, float] = (-25.0, 25.0)
    """Range of the tip's start yaw about the vertical, relative to pointing straight down (deg)."""
    start_tilt_deg: float = 10.0
    """Largest start tilt away from vertical (deg)."""
    success_depth_fraction: float = 0.9
    """Fraction of the hole depth the tip must reach."""
    success_lateral_tol: float = 0.003
    """Largest lateral (xy) tip error at success (m)."""
    object_position_noise: float = 0.0
    """Std (m, per axis) of white Gaussian noise on the held block's observed position (the
    first 3 observation entries) at every observation, drawn from the episode's seed stream
    (``resbench.tasks.observation_noise``); success and reward read the true pose. 0 (the
    benchmark's default): exact observations, no draw at all."""

    def __post_init__(self):
        super().__post_init__()
        positive = ("peg_mass", "grasp_depth", "target_half_width", "floor_thickness",
                    "episode_seconds", "policy_hz", "physics_hz", "success_lateral_tol")
        for name in positive:
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} = {getattr(self, name)!r} must be > 0")
        if any(not h > 0 for h in self.peg_half_size):
            raise ValueError(f"peg_half_size = {list(self.peg_half_size)} must be 3 lengths > 0")
        if not self.peg_modelled_mass >= 0 or not self.friction >= 0:
            raise ValueError(f"peg_modelled_mass ({self.peg_modelled_mass}) and friction "
                             f"({self.friction}) must be >= 0")
        for name in ("target_x", "target_y", "target_yaw_deg", "start_x", "start_y", "start_z",
                     "start_yaw_deg"):
            lo, hi = getattr(self, name)
            if not lo <= hi:
                raise ValueError(f"{name} = [{lo}, {hi}] must be a range [low, high] with "
                                 f"low <= high")
        if not 0 <= self.start_tilt_deg < 90:
            raise ValueError(f"start_tilt_deg = {self.start_tilt_deg} must be in [0, 90)")
        if not 0 < self.success_depth_fraction <= 1:
            raise ValueError(f"success_depth_fraction = {self.success_depth_fraction} must be "
                             f"in (0, 1]")
        if self.episode_seconds * self.policy_hz < 1:
            raise ValueError(f"episode_seconds * policy_hz = "
                             f"{self.episode_seconds * self.policy_hz:g} must give >= 1 step")
        if not 0 < self.clearance < 0.02:
            raise ValueError(f"clearance {self.clearance} m must be in (0, 0.02)")
        if self.hole_depth <= 0 or self.hole_depth >= 2 * self.peg_half_size[2] - self.grasp_depth:
            raise ValueError(f"hole_depth {self.hole_depth} m must be positive and shorter than "
                             f"the block's free length")
        ratio = self.physics_hz / self.policy_hz
        if abs(ratio - round(ratio)) > 1e-9:
            raise ValueError("physics_hz must be a multiple of policy_hz")
        check_noise_std("object_position_noise", self.object_position_noise)

    @property
    def hole_half_side(self) -> float:
        return self.peg_half_size[0] + 0.5 * self.clearance


@dataclass(frozen=True)
class EpisodeLayout:
    """The random draws of one episode."""

    target: Pose
    """Target frame in the world (robot base) frame."""
    tip_start: Pose
    """Start pose of the tip in the world frame."""

    @property
    def tip_start_in_target(self) -> Pose:
        return self.target.inv() * self.tip_start


def sample_layout(cfg: BlockInsertionConfig, rng: np.random.Generator) -> EpisodeLayout:
    """Draw the target block's pose and the tip's start pose (see Randomizations)."""
    u = rng.uniform
    target_height = cfg.floor_thickness + cfg.hole_depth
    target = Pose(np.array([u(*cfg.target_x), u(*cfg.target_y), target_height]),
                  yaw_quat(np.deg2rad(u(*cfg.target_yaw_deg))))
    down = np.array([1.0, 0.0, 0.0, 0.0])  # block hanging straight down (tip z up, x along x)
    yaw = yaw_quat(np.deg2rad(u(*cfg.start_yaw_deg)))
    axis_angle = rng.uniform(0, 2 * np.pi)
    tilt = quat_exp(np.deg2rad(u(0, cfg.start_tilt_deg))
                    * np.array([np.cos(axis_angle), np.sin(axis_angle), 0.0]))
    q_start = quat_normalize(quat_mul(tilt, quat_mul(yaw, down)))
    p_start = np.array([u(*cfg.start_x), u(*cfg.start_y), u(*cfg.start_z)])
    return EpisodeLayout(target, Pose(p_start, q_start))


class BlockInsertionTask(RatedTask):
    __doc__ = __doc__
    config_class = BlockInsertionConfig
    physics_solver = "pgs"
    """PGS on both engines (PyBullet's solver is one). Under SAPIEN's default TGS the arm's
    joints at rest report a constant false velocity of up to 2.4e-3 rad/s while their positions
    do not move, which the friction and the observation then read; PGS reports the velocity the
    positions show and ends at PyBullet's tip error (``results/README.md``, tested in
    ``tests/tasks/test_impedance.py``)."""

    def __init__(self, config: BlockInsertionConfig):
        super().__init__(config)
        c = config
        self._n_steps = c.episode_steps
        self.p_goal = np.array([0.0, 0.0, -c.hole_depth])
        self.robot: PandaRobot = make_robot(
            "panda", held_block=self._held_block(c.peg_mass), modelled_mass=c.peg_modelled_mass,
            gains=c.gains, joint_friction=c.joint_friction, physics_dt=self.physics_dt,
            name=ROBOT, frame=TIP)
        self.layout: EpisodeLayout | None = None
        self.position_noise = PositionNoise(c.object_position_noise)

    # -- description ---------------------------------------------------------------------------
    @property
    def observation_space(self):
        low = np.full(14, -np.inf, dtype=np.float32)
        high = np.full(14, np.inf, dtype=np.float32)
        low[13], high[13] = 0.0, 1.0
        return gym.spaces.Box(low, high, dtype=np.float32)

    @property
    def action_space(self):
        low = np.array([-1.0, -1.0, -0.5, -1, -1, -1, -1], dtype=np.float32)
        high = np.array([1.0, 1.0, 1.0, 1, 1, 1, 1], dtype=np.float32)
        return gym.spaces.Box(low, high, dtype=np.float32)

    def cameras(self):
        return {"front": Camera("front", eye=(1.0, 0.45, 0.45), target=(0.45, 0.0, 0.15),
                                up=(0, 0, 1), width=320, height=240, fov_deg=45.0)}

    # -- hooks -----------------------------------------------------------------------------------
    def _held_block(self, mass: float) -> HeldBlock:
        return HeldBlock(half_size=self.config.peg_half_size, mass=mass,
                         grasp_depth=self.config.grasp_depth)

    def build(self, engine: Engine) -> None:
        c = self.config
        engine.add_ground(friction=c.friction)
        self.robot.build(engine)   # the Panda holding the block; its controller's model
        engine.add_compound_boxes(TARGET, self._target_boxes(), Pose.identity(), mass=0.0,
                                  friction=c.friction, color=(0.2, 0.45, 0.8, 1.0))

    def _target_boxes(self) -> list[tuple[tuple[float, float, float], Pose]]:
        """Floor + 4 walls around a square hole; local frame = the hole's mouth centre."""
        c = self.config
        W, h, d, f = c.target_half_width, c.hole_half_side, c.hole_depth, c.floor_thickness
        t = 0.5 * (W - h)  # half thickness of a wall
        wz = -0.5 * d
        I = np.array([1.0, 0, 0, 0])
        return [
            ((W, W, 0.5 * f), Pose(np.array([0, 0, -d - 0.5 * f]), I)),
            ((t, W, 0.5 * d), Pose(np.array([h + t, 0, wz]), I)),
            ((t, W, 0.5 * d), Pose(np.array([-h - t, 0, wz]), I)),
            ((h, t, 0.5 * d), Pose(np.array([0, h + t, wz]), I)),
            ((h, t, 0.5 * d), Pose(np.array([0, -h - t, wz]), I)),
        ]

    def initialize_episode(self, engine: Engine, rng: np.random.Generator) -> None:
        self.layout = layout = sample_layout(self.config, rng)
        engine.set_body_pose(TARGET, Pose(layout.target.p, layout.target.q))
        self.robot.reset(engine, self.robot.inverse_kinematics(layout.tip_start, PANDA_READY))
        self.T_world_target = layout.target
        self.T_target_world = layout.target.inv()
        self.position_noise.start(rng)   # spawned: the draws above are the noise-free ones

    def apply_action(self, engine: Engine, action: np.ndarray) -> None:
        n = np.linalg.norm(action[3:7])
        if not n > 1e-6:
            raise ValueError(f"action quaternion {action[3:7]} has norm {n}; it must be non-zero")
        self.robot.set_target(engine, self.T_world_target * Pose(action[:3].copy(),
                                                                 action[3:7] / n))

    def control(self, engine: Engine) -> None:
        self.robot.control(engine)   # impedance torques + the plant's joint friction

    def run_substeps(self, engine: Engine, n: int) -> None:
        self.robot.run(engine, n)    # the same loop, bound once (PandaRobot.run)

    def tip_in_target(self, engine: Engine) -> Pose:
        return self.T_target_world * self.robot.frame_pose(engine)

    def observe(self, engine: Engine, step: int) -> np.ndarray:
        tip = self.tip_in_target(engine)
        v, w = self.robot.frame_velocity(engine)
        qi = quat_conj(self.T_world_target.q)
        obs = np.concatenate([self.position_noise.apply(tip.p), tip.q, quat_rotate(qi, v),
                              quat_rotate(qi, w), [step / self._n_steps]])
        return obs.astype(np.float32)

    def evaluate(self, engine: Engine, step: int) -> dict:
        c = self.config
        tip = self.tip_in_target(engine)
        finite = bool(np.all(np.isfinite(tip.p)) and np.all(np.isfinite(tip.q)))
        pos_err = float(np.linalg.norm(tip.p - self.p_goal))
        ori_err = quat_angle(tip.q, Q_GOAL)
        depth = float(-tip.p[2])
        lateral = float(np.linalg.norm(tip.p[:2]))
        success = depth >= c.success_depth_fraction * c.hole_depth and \
            lateral <= c.success_lateral_tol
        return {"success": bool(success and finite), "fail": not finite,
                "pos_error_mm": 1e3 * pos_err, "ori_error_deg": float(np.rad2deg(ori_err)),
                "depth_mm": 1e3 * depth, "lateral_mm": 1e3 * lateral}

    def reward(self, engine: Engine, info: dict) -> float:
        lateral = info["lateral_mm"] * 1e-3
        height = max(0.0, self.config.hole_depth - info["depth_mm"] * 1e-3)
        theta = np.deg2rad(info["ori_error_deg"])
        r = 1.0 - np.tanh(lateral / 0.01)            # stage 1: over the hole
        r += 1.0 - np.tanh(height / 0.04)            # stage 2: down into the hole
        r += 0.5 * (1.0 - np.tanh(theta / 0.1))      # stage 3: aligned
        r += 1.0 * float(info["success"])            # stage 4: inserted
        return float(r)
