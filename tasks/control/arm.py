"""The Panda as one robot object: its URDF, its 1 kHz Cartesian impedance controller, the
controller's model, and the plant's joint friction.

A task picks it by name (``resbench.tasks.robots.make_robot("panda", ...)``) and talks to it in
the world frame: ``build`` once, ``reset`` per episode, ``set_target`` at the policy rate,
``control`` at the physics rate. Block insertion used to build the URDF, the pinocchio model and
the controller itself; now it only says which block the hand holds.

**Plant joint friction** (physics, applied by the robot on every engine alike, never known to the
controller): ``τ_f = −b q̇ − f_c tanh(q̇ / v_s)`` (:class:`JointFriction`), integrated *linearly
implicitly* in q̇ per joint. Near rest the Coulomb term is a damping ``f_c / v_s`` (20 N·m·s/rad
with the defaults); on the wrist joints' small inertia ``dt · f_c / v_s · (M⁻¹)ⱼⱼ`` exceeds 2 at
1 kHz, and the explicit law then reverses the joint's velocity at every step: a two-step limit
cycle at ±0.0175 rad/s on joint 7 on both engines, which every observation read at the same
phase as a constant false velocity (measured, ``results/README.md``). The
linearly implicit torque is the one a backward-Euler step of the joint under friction alone
would apply, linearised at the current q̇::

    τ_f = −(b q̇ + f_c tanh(u)) / (1 + a (b + (f_c / v_s)(1 − tanh²(u)))),  u = q̇ / v_s,
    a   = dt · (M⁻¹)ⱼⱼ   (the joint's velocity response to its own torque over one step)

so friction alone can slow a joint to rest but never reverse it within one step; away from rest
(``a c ≪ 1``) it is the explicit law. ``M`` is the **plant's** joint-space inertia (the URDF with
the held block's real mass), refreshed at the policy rate with the controller's damping.
"""

from __future__ import annotations

import numpy as np

from resbench.tasks.control.impedance import (
    CartesianImpedanceController, ImpedanceGains, JointFriction)
from resbench.tasks.control.kernels import add_friction, friction_size
from resbench.tasks.geometry import Pose
from resbench.tasks.robots.model import RobotModel
from resbench.tasks.robots.panda import HELD_BLOCK_LINK, HeldBlock, build_panda_urdf
from resbench.tasks.sim.base import Engine

PANDA_READY = np.array([0.0, -np.pi / 4, 0.0, -3 * np.pi / 4, 0.0, np.pi / 2, np.pi / 4])
"""The Panda's usual 'ready' posture, the start of the reset IK."""


class PlantJointFriction:
    """The plant's joint friction, linearly implicit in q̇ (module docstring)."""

    def __init__(self, friction: JointFriction, dt: float):
        n = len(friction.viscous)
        self.packed = np.zeros(friction_size(n))
        """[b, f_c, c₁, c₂, 1 / v_s] (``kernels.impedance_friction_torque``); ``b``, ``fc``,
        ``_c1`` and ``_c2`` are views of it, so ``refresh`` updates it in place."""
        self.b, self.fc = self.packed[0:n], self.packed[n:2 * n]
        self._c1, self._c2 = self.packed[2 * n:3 * n], self.packed[3 * n:4 * n]
        self.b[:], self.fc[:] = friction.viscous, friction.coulomb
        self.inv_vs = self.packed[4 * n] = 1.0 / friction.stribeck_velocity
        self.dt = float(dt)
        self.refresh(np.zeros(n))

    def refresh(self, minv_diag: np.ndarray) -> None:
        """Take the plant's ``(M⁻¹)ⱼⱼ`` (n,) at the current configuration."""
        a = self.dt * np.asarray(minv_diag, dtype=float)
        alpha = self.fc * self.inv_vs
        self._c1[:] = 1.0 + a * (self.b + alpha)      # denominator = c₁ − c₂ tanh²(u)
        self._c2[:] = a * alpha

    def add_to(self, tau: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """``tau += τ_f(q̇)`` in place (compiled, ``kernels.add_friction``); returns ``tau``."""
        add_friction(tau, qd, self.b, self.fc, self.inv_vs, self._c1, self._c2)
        return tau

    def torque(self, qd: np.ndarray) -> np.ndarray:
        """τ_f(q̇) (n,) alone."""
        return self.add_to(np.zeros_like(self.b), np.asarray(qd, dtype=float))


class PandaRobot:
    """Panda with a rigidly held block, Cartesian impedance at the physics rate, plant friction.

    Args:
        held_block: the block between the fingers in the **plant** (its real mass).
        modelled_mass: the block's mass in the **controller's** model (kg; 0 = unknown load).
        gains: impedance gains; ``joint_friction``: the plant's friction; ``physics_dt``: s.
        name: articulation name in the engine; ``frame``: the controlled link.
    """

    def __init__(self, held_block: HeldBlock, modelled_mass: float = 0.0,
                 gains: ImpedanceGains = ImpedanceGains(),
                 joint_friction: JointFriction = JointFriction(), physics_dt: float = 1e-3,
                 name: str = "panda", frame: str = HELD_BLOCK_LINK):
        self.name = name
        self.frame = frame
        self.held_block = held_block
        self.gains = gains
        self.urdf = build_panda_urdf(held_block)
        self.model_urdf = build_panda_urdf(HeldBlock(held_block.half_size, modelled_mass,
                                                     held_block.grasp_depth))
        self.friction = PlantJointFriction(joint_friction, physics_dt)
        self.model: RobotModel | None = None
        self.plant_model: RobotModel | None = None
        self.controller: CartesianImpedanceController | None = None

    # -- build / reset -------------------------------------------------------------------------
    def build(self, engine: Engine) -> None:
        """Load the arm (fixed base at the world origin); build the controller's model from the
        same URDF with the block's mass as the controller knows it."""
        engine.load_urdf(self.name, self.urdf, Pose.identity(), fixed_base=True)
        joints = engine.joint_names(self.name)
        self.model = RobotModel(self.model_urdf, self.frame, joints)
        self.plant_model = RobotModel(self.urdf, self.frame, joints)
        self.controller = CartesianImpedanceController(self.model, self.gains)
        # the law plus the plant friction, one kernel call with every lookup bound
        self._torque = self.controller.torque_fn(self.friction.packed)

    def inverse_kinematics(self, pose: Pose, q_ref: np.ndarray = PANDA_READY) -> np.ndarray:
        """Joint configuration putting the controlled frame at world ``pose`` (from ``q_ref``)."""
        return self.model.inverse_kinematics(pose, q_ref)

    def reset(self, engine: Engine, q0: np.ndarray) -> None:
        """Teleport to ``q0`` at rest; null-space posture and set-point = where it stands."""
        engine.set_joint_state(self.name, q0, np.zeros_like(q0))
        self.controller.posture = np.array(q0, dtype=float)
        self._refresh(self.model.frame_pose(q0), q0)

    # -- control -------------------------------------------------------------------------------
    def set_target(self, engine: Engine, target_world: Pose) -> None:
        """New set-point of the controlled frame (world), at the policy rate."""
        q, _ = engine.get_joint_state(self.name)
        self._refresh(target_world, q)

    def _refresh(self, target_world: Pose, q: np.ndarray) -> None:
        self.controller.set_target(target_world, q)
        self.friction.refresh(np.linalg.inv(self.plant_model.mass_matrix(q)).diagonal())

    def control(self, engine: Engine) -> None:
        """One physics-rate step: motor torques (clipped) plus the plant's friction."""
        q, qd = engine.get_joint_state(self.name)
        engine.set_joint_torques(self.name, self._torque(q, qd))

    def run(self, engine: Engine, n: int) -> None:
        """``n`` physics steps, each ``control(engine)`` then ``engine.step(1)`` — the same
        torques, bit for bit (tested) — through the engine's ``torque_loop``: the policy
        step's hot loop."""
        engine.torque_loop(self.name, self._torque, n)

    def frame_pose(self, engine: Engine) -> Pose:
        """World pose of the controlled frame, read from the engine."""
        return engine.get_link_pose(self.name, self.frame)

    def frame_velocity(self, engine: Engine) -> tuple[np.ndarray, np.ndarray]:
        """World linear and angular velocity of the controlled frame, from the engine."""
        return engine.get_link_velocity(self.name, self.frame)
