"""Trigger lever: a floating dexterous hand pulls a spring-loaded lever through a reference angle
profile and lets it go.

**Task description.** A lever stands on the table: a bar (``bar_length`` long) on a horizontal
hinge ``pivot_height`` above the table, held upright by a return spring (stiffness
``spring_stiffness``, damping ``spring_damping``: the engines' implicit joint drive towards 0).
The hand starts behind and above the bar. It must reach behind the bar and pull it towards the
front (−x of the lever frame) along the reference angle profile θ_ref(t): 0 until
``profile_times[0]``, a smooth (cosine) rise to ``target_angle`` by ``profile_times[1]``, a hold
until ``profile_times[2]``, a smooth return to 0 by ``profile_times[3]``, then released (no
contact). The hand moves the lever through contact and friction only: nothing attaches it.

Frames. The *lever frame* has its origin on the table under the hinge, z up, y along the hinge,
the bar on its z axis at θ = 0. θ > 0 tilts the bar's top towards −x (the hinge axis is −y).
The hand's mount frame is the world frame yawed by 90° (so the fingers never point along the
mount's x axis, where the wrist's Euler angles are singular; ``resbench.tasks.robots.hand_specs``).

**Randomizations** (every draw from the env's seeded generator):
- lever on the table: x ∈ ``lever_x``, y ∈ ``lever_y`` (m), yaw ∈ ``lever_yaw_deg``;
- hand start, in the lever frame: palm x ∈ ``start_x``, y ∈ ``start_y``, height above the
  bar's top ∈ ``start_dz`` (m), fingers up and palm towards −x, yaw offset ∈ ``start_yaw_deg``.

**Observations** (2n + 11,) with n the hand's movable joints (22 Allegro, 18 Inspire): joint
positions (n; wrist targets' frame = mount frame, rad | m), joint velocities (n), palm pose in
the lever frame (p 3, q wxyz 4), lever angle θ and velocity θ̇, episode phase t / T, and
θ_ref at this phase.

**Actions** (6 + k,): joint position targets of the wrist (x, y, z in m, roll, pitch, yaw in rad,
mount frame) and of the k actuated finger joints (rad), at ``policy_hz`` (20 Hz); the engines'
joint drives track them at ``physics_hz`` (240 Hz: 12 physics steps per action).

**Reward** (ManipTrans-style tracking of the object's reference progression)::

    r = exp(−|θ − θ_ref| / 0.1)                    # stage 1: the lever angle on its reference
      + 0.5 exp(−|θ̇ − θ̇_ref| / 1.0)                # stage 2: its velocity on the reference's
      + 0.5 · contact · [θ_ref > 0.01]             # stage 3: touching the bar while pulling
      + 0.5 · (1 − contact) · [t ≥ profile_times[3]]   # stage 4: hands off once released

**Success conditions** (thresholds in the config): |θ − θ_ref| ≤ ``track_tol`` (0.12 rad) at
**every** step of the episode; the lever reached θ ≥ ``target_angle − reach_tol`` (0.42 rad);
at the last step |θ| ≤ ``release_tol`` (0.05 rad) and the hand does not touch the bar.
``fail`` only for a diverged simulation.

**Contact modelling** (the same on both engines): friction 1.0 on the hand and the lever;
no hand self-collision (its links never collide with each other; the hand holds no object
between its fingers in this task); lever base and table static.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from resbench.tasks.hand_task import HandTask, HandTaskConfig, check_hand_config
from resbench.tasks.geometry import Pose, yaw_quat
from resbench.tasks.robots.assets import cached_dir, content_hash
from resbench.tasks.sim.base import Camera, Engine

LEVER = "lever"
BAR = "lever_bar"
HINGE = "lever_hinge"
MOUNT = Pose(np.zeros(3), yaw_quat(math.pi / 2))
"""World pose of the hand's mount frame (see Frames)."""


@dataclass(frozen=True)
class TriggerLeverConfig(HandTaskConfig):
    """Configuration of ``trigger-lever``; the defaults are the benchmark's."""

    hand: Literal["allegro", "inspire"] = "allegro"
    """Hand model."""
    episode_seconds: float = 3.0
    """Duration of an episode (s)."""
    policy_hz: float = 20.0
    """Rate of actions (Hz)."""
    physics_hz: float = 240.0
    """Physics rate (Hz); a multiple of ``policy_hz``."""
    bar_length: float = 0.16
    """Length of the bar above the hinge (m)."""
    bar_thickness: float = 0.02
    """Bar thickness along the lever's x (m)."""
    bar_width: float = 0.06
    """Bar width along the hinge (m)."""
    bar_mass: float = 0.1
    """Bar mass (kg)."""
    pivot_height: float = 0.04
    """Hinge height above the table (m)."""
    spring_stiffness: float = 0.6
    """Return spring about the hinge (N·m/rad)."""
    spring_damping: float = 0.02
    """Hinge damping (N·m·s/rad)."""
    target_angle: float = 0.5
    """Peak of the reference profile (rad)."""
    profile_times: tuple[float, float, float, float] = (1.0, 1.8, 2.2, 2.8)
    """Start of the rise, end of the rise, end of the hold, end of the return (s)."""
    track_tol: float = 0.12
    """Largest |θ − θ_ref| allowed at any step (rad)."""
    reach_tol: float = 0.08
    """The lever must reach ``target_angle − reach_tol`` (rad)."""
    release_tol: float = 0.05
    """Largest |θ| at the last step (rad)."""
    friction: float = 1.0
    """Friction coefficient of the hand and the lever."""
    lever_x: tuple[float, float] = (0.47, 0.53)
    """Range of the lever's x on the table (m)."""
    lever_y: tuple[float, float] = (-0.04, 0.04)
    """Range of the lever's y (m)."""
    lever_yaw_deg: tuple[float, float] = (-15.0, 15.0)
    """Range of the lever's yaw (deg)."""
    start_x: tuple[float, float] = (0.10, 0.14)
    """Range of the palm's start x in the lever frame (m; behind the bar)."""
    start_y: tuple[float, float] = (-0.03, 0.03)
    """Range of the palm's start y in the lever frame (m)."""
    start_dz: tuple[float, float] = (0.05, 0.09)
    """Range of the palm's start height above the bar's top (m)."""
    start_yaw_deg: tuple[float, float] = (-10.0, 10.0)
    """Range of the hand's start yaw offset (deg)."""

    def __post_init__(self):
        super().__post_init__()
        for name in ("episode_seconds", "policy_hz", "physics_hz", "bar_length", "bar_thickness",
                     "bar_width", "bar_mass", "pivot_height", "spring_stiffness", "target_angle",
                     "track_tol", "reach_tol", "release_tol"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} = {getattr(self, name)!r} must be > 0")
        if not self.spring_damping >= 0 or not self.friction >= 0:
            raise ValueError("spring_damping and friction must be >= 0")
        if self.target_angle >= 1.2:
            raise ValueError(f"target_angle = {self.target_angle} rad must be < 1.2 (the hinge's "
                             "upper limit)")
        t = self.profile_times
        if not 0 <= t[0] < t[1] <= t[2] < t[3] <= self.episode_seconds:
            raise ValueError(f"profile_times = {list(t)} must be increasing within the episode "
                             f"(0 <= rise start < rise end <= hold end < return end <= "
                             f"{self.episode_seconds})")
        check_hand_config(self, ("lever_x", "lever_y", "lever_yaw_deg", "start_x", "start_y", "start_dz",
                     "start_yaw_deg"))


def reference_angle(cfg: TriggerLeverConfig, t: float) -> tuple[float, float]:
    """``(θ_ref, θ̇_ref)`` at time ``t`` (s): the profile of the task description, with
    cosine ramps ``θ = A (1 − cos(π s)) / 2``, ``s`` the ramp's fraction."""
    t0, t1, t2, t3 = cfg.profile_times
    a = cfg.target_angle
    if t < t0 or t >= t3:
        return 0.0, 0.0
    if t < t1:
        s = (t - t0) / (t1 - t0)
        return a * (1 - math.cos(math.pi * s)) / 2, a * math.pi * math.sin(math.pi * s) / (2 * (t1 - t0))
    if t < t2:
        return a, 0.0
    s = (t - t2) / (t3 - t2)
    return a * (1 + math.cos(math.pi * s)) / 2, -a * math.pi * math.sin(math.pi * s) / (2 * (t3 - t2))


def lever_urdf(cfg: TriggerLeverConfig) -> str:
    """URDF text of the lever: a static base block and the bar on a revolute hinge about −y."""
    L, th, w, m = cfg.bar_length, cfg.bar_thickness, cfg.bar_width, cfg.bar_mass
    ixx = m * (L**2 + w**2) / 12
    iyy = m * (L**2 + th**2) / 12
    izz = m * (w**2 + th**2) / 12
    base_h = cfg.pivot_height - 0.01
    return f"""<?xml version="1.0"?>
<robot name="lever">
  <link name="lever_base">
    <inertial><mass value="1.0"/><inertia ixx="1e-3" iyy="1e-3" izz="1e-3" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><origin xyz="0 0 {base_h / 2}"/><geometry><box size="0.06 {w + 0.04} {base_h}"/></geometry></collision>
    <visual><origin xyz="0 0 {base_h / 2}"/><geometry><box size="0.06 {w + 0.04} {base_h}"/></geometry>
      <material name="base_grey"><color rgba="0.35 0.35 0.4 1"/></material></visual>
  </link>
  <joint name="{HINGE}" type="revolute">
    <parent link="lever_base"/><child link="{BAR}"/>
    <origin xyz="0 0 {cfg.pivot_height}"/><axis xyz="0 -1 0"/>
    <limit lower="-0.3" upper="1.2" effort="100" velocity="20"/>
  </joint>
  <link name="{BAR}">
    <inertial><origin xyz="0 0 {L / 2}"/><mass value="{m}"/>
      <inertia ixx="{ixx}" iyy="{iyy}" izz="{izz}" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><origin xyz="0 0 {L / 2}"/><geometry><box size="{th} {w} {L}"/></geometry></collision>
    <visual><origin xyz="0 0 {L / 2}"/><geometry><box size="{th} {w} {L}"/></geometry>
      <material name="bar_red"><color rgba="0.85 0.2 0.15 1"/></material></visual>
  </link>
</robot>
"""


class TriggerLeverTask(HandTask):
    __doc__ = __doc__
    config_class = TriggerLeverConfig
    mount = MOUNT
    obs_extra = 11

    def __init__(self, config: TriggerLeverConfig):
        super().__init__(config)
        self.T_world_lever = Pose.identity()
        self._ok = True
        self._max_angle = 0.0
        self._max_err = 0.0

    # -- description ---------------------------------------------------------------------------
    def cameras(self):
        return {"side": Camera("side", eye=(0.62, -0.55, 0.32), target=(0.52, 0.0, 0.14),
                               width=640, height=480, fov_deg=45.0)}

    def object_points(self, engine: Engine) -> list[np.ndarray]:
        """The lever's bar."""
        return [engine.get_link_pose(LEVER, BAR).p]

    # -- hooks -----------------------------------------------------------------------------------
    def build(self, engine: Engine) -> None:
        c = self.config
        engine.add_ground(friction=c.friction)
        text = lever_urdf(c)
        folder = cached_dir("lever-" + content_hash(text),
                            lambda tmp: (tmp / "lever.urdf").write_text(text))
        engine.load_urdf(LEVER, folder / "lever.urdf", Pose.identity(), fixed_base=True)
        engine.set_joint_drives(LEVER, c.spring_stiffness, c.spring_damping)
        engine.set_joint_drive_targets(LEVER, [0.0])
        self.robot.build(engine)
        engine.set_friction(LEVER, c.friction)
        engine.set_friction(self.robot.name, c.friction)

    def initialize_episode(self, engine: Engine, rng: np.random.Generator) -> None:
        c = self.config
        u = rng.uniform
        lever = Pose(np.array([u(*c.lever_x), u(*c.lever_y), 0.0]),
                     yaw_quat(np.deg2rad(u(*c.lever_yaw_deg))))
        engine.set_root_pose(LEVER, lever)
        engine.set_joint_state(LEVER, [0.0], [0.0])
        self.T_world_lever = lever
        top = c.pivot_height + c.bar_length
        palm_l = Pose(np.array([u(*c.start_x), u(*c.start_y), top + u(*c.start_dz)]),
                      yaw_quat(math.pi + np.deg2rad(u(*c.start_yaw_deg))))
        q_wrist = self.robot.wrist_q(lever * palm_l)
        self.robot.reset(engine, q_wrist)
        self._ok, self._max_angle, self._max_err = True, 0.0, 0.0
        self.position_noise.start(rng)   # spawned: the draws above are the noise-free ones

    def lever_angle(self, engine: Engine) -> tuple[float, float]:
        q, qd = engine.get_joint_state(LEVER)
        return float(q[0]), float(qd[0])

    def observe(self, engine: Engine, step: int) -> np.ndarray:
        q, qd = engine.get_joint_state(self.robot.name)
        lever = self.T_world_lever      # the lever frame as observed (its position noisy)
        lever = Pose(self.position_noise.apply(lever.p), lever.q)
        palm = lever.inv() * self.robot.wrist_pose(engine)
        theta, theta_d = self.lever_angle(engine)
        ref, _ = reference_angle(self.config, step / self.config.policy_hz)
        obs = np.concatenate([q, qd, palm.p, palm.q,
                              [theta, theta_d, step / self._n_steps, ref]])
        return obs.astype(np.float32)

    def evaluate(self, engine: Engine, step: int) -> dict:
        c = self.config
        theta, theta_d = self.lever_angle(engine)
        t = step / c.policy_hz
        ref, ref_d = reference_angle(c, t)
        err = abs(theta - ref)
        finite = math.isfinite(theta) and math.isfinite(theta_d)
        if step == 0:
            self._ok, self._max_angle, self._max_err = True, 0.0, 0.0
        self._max_err = max(self._max_err, err)
        self._max_angle = max(self._max_angle, theta)
        self._ok = self._ok and err <= c.track_tol
        contact = engine.in_contact(self.robot.name, f"{LEVER}/{BAR}")
        last = step >= self._n_steps
        success = (last and self._ok and self._max_angle >= c.target_angle - c.reach_tol
                   and abs(theta) <= c.release_tol and not contact)
        return {"success": bool(success and finite), "fail": not finite,
                "success_possible": bool(self._ok and finite),
                "angle_error": err, "max_angle_error": self._max_err,
                "max_angle": self._max_angle, "angle": theta, "contact": float(contact),
                "_ref": ref, "_ref_d": ref_d, "_theta_d": theta_d, "_t": t}

    def reward(self, engine: Engine, info: dict) -> float:
        c = self.config
        contact = info["contact"] > 0
        r = math.exp(-info["angle_error"] / 0.1)                              # stage 1
        r += 0.5 * math.exp(-abs(info["_theta_d"] - info["_ref_d"]) / 1.0)    # stage 2
        r += 0.5 * float(contact and info["_ref"] > 0.01)                     # stage 3
        r += 0.5 * float((not contact) and info["_t"] >= c.profile_times[3])  # stage 4
        return float(r)
