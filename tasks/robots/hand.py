"""A floating-wrist dexterous hand as one robot object, as ManiSkill's agents bundle theirs.

:class:`HandRobot` bundles the hand's URDF (derived once, ``resbench.tasks.robots.hand_urdf``),
its spec (``resbench.tasks.robots.hand_specs``: joints, mimic coupling, SI drive gains) and the
joint-position law that turns a policy's action into drive targets
(``resbench.tasks.control.hand``). A task picks it by name
(``make_robot("allegro" | "inspire", mount=...)``): ``build`` once, ``reset`` per episode,
``apply`` at the policy rate; the engines' joint drives do the work at the physics rate.
"""

from __future__ import annotations

import numpy as np

from resbench.tasks.control.hand import joint_targets, wrist_feedforward
from resbench.tasks.geometry import Pose, quat_rotate
from resbench.tasks.robots.hand_specs import (
    HandSpec, hand_joint_names, hand_spec, wrist_pose_from_q, wrist_q_from_pose)
from resbench.tasks.robots.hand_urdf import hand_mass, hand_urdf
from resbench.tasks.sim.base import Engine


class HandRobot:
    """A floating-wrist hand: URDF (derived once), joint-target controller, joint bookkeeping.

    Args:
        hand: hand name (``"allegro"`` | ``"inspire"``).
        name: articulation name in the engine.
        mount: world pose of the wrist joints' mount frame (``load_urdf``'s base pose); the
            wrist targets of an action are in this frame. Its z axis must be the world's (the
            feed-forward on ``wrist_z`` assumes it). Pick it so that the fingers never point
            along its x axis, where the wrist's Euler angles are singular (``hand_specs``).
        finger_drive_scale: factor on the finger joints' drive stiffness and damping (both, so
            the drives' time constant kd / kp stays the spec's; the torque limit stays the
            spec's); 1 = the spec's gains. The wrist's drives are never scaled.
    """

    def __init__(self, hand: str = "allegro", name: str = "hand", mount: Pose | None = None,
                 finger_drive_scale: float = 1.0):
        self.spec: HandSpec = hand_spec(hand)
        self.name = name
        self.mount = Pose.identity() if mount is None else mount
        up = quat_rotate(self.mount.q, np.array([0.0, 0.0, 1.0]))
        if abs(float(up[2]) - 1.0) > 1e-9:
            raise ValueError(f"the hand's mount frame must keep the world's z axis up; its z "
                             f"axis is {up.round(3).tolist()}")
        self.joint_names = hand_joint_names(self.spec)
        self.n_joints = len(self.joint_names)
        self.n_actions = 6 + len(self.spec.finger_joints)
        self.mass = hand_mass(self.spec)
        if not finger_drive_scale > 0 or not np.isfinite(finger_drive_scale):
            raise ValueError(f"finger_drive_scale = {finger_drive_scale!r} must be a finite "
                             f"number > 0 (1 = the hand's own gains)")
        self._kp, self._kd, self._limit = self.spec.drive_gains()
        if finger_drive_scale != 1.0:        # fingers follow the 6 wrist joints
            self._kp[6:] *= finger_drive_scale
            self._kd[6:] *= finger_drive_scale
        col = {j: i for i, j in enumerate(self.spec.all_finger_joints)}
        self._leader_cols = np.array([6 + col[j] for j in self.spec.finger_joints], dtype=int)
        self._mimic = [(6 + col[f], 6 + col[l], m, o) for f, l, m, o in self.spec.mimic]
        self._low, self._high = _urdf_limits(hand_urdf(self.spec), self.joint_names)

    # -- build ---------------------------------------------------------------------------------
    def build(self, engine: Engine, self_collision: bool = False) -> None:
        """Load the hand at the world origin (mount frame = world) and turn its drives on."""
        engine.load_urdf(self.name, hand_urdf(self.spec), self.mount, fixed_base=True,
                         self_collision=self_collision)
        got = engine.joint_names(self.name)
        if got != self.joint_names:
            raise RuntimeError(f"engine joint order {got} differs from the hand's {self.joint_names}")
        engine.set_joint_drives(self.name, self._kp, self._kd, self._limit)
        engine.set_joint_torques(self.name, wrist_feedforward(self.mass, self.n_joints))

    # -- actions <-> joint targets ---------------------------------------------------------------
    def action_limits(self) -> tuple[np.ndarray, np.ndarray]:
        """``(low, high)`` of an action: wrist x, y, z (m), roll, pitch, yaw (rad), then the
        actuated finger joints (rad), from the URDF's joint limits."""
        cols = np.concatenate([np.arange(6), self._leader_cols])
        return self._low[cols].copy(), self._high[cols].copy()

    def targets(self, action: np.ndarray) -> np.ndarray:
        """All-joint drive targets (n_joints,) from an action (n_actions,), mimic followers
        coupled (``control.hand.joint_targets``)."""
        return joint_targets(action, self.n_joints, self._leader_cols, self._mimic)

    def apply(self, engine: Engine, action: np.ndarray) -> None:
        """Send an action's targets to the engine's drives (held until the next action)."""
        engine.set_joint_drive_targets(self.name, self.targets(action))

    @property
    def hold_q_indices(self) -> tuple[int, ...]:
        """Positions in the joint vector of the action's entries (wrist 6, actuated fingers):
        ``q[hold_q_indices]`` is the action that holds the hand where it is."""
        return tuple(int(i) for i in np.concatenate([np.arange(6), self._leader_cols]))

    def rest_action(self, wrist_q) -> np.ndarray:
        """The action holding the wrist at ``wrist_q`` (6,) with the fingers at rest."""
        return np.concatenate([np.asarray(wrist_q, dtype=float), self.spec.rest_finger_q])

    def reset(self, engine: Engine, wrist_q, finger_q=None) -> None:
        """Teleport to ``wrist_q`` (6,) with fingers at ``finger_q`` (actuated, default rest),
        zero velocity, drives targeting that configuration."""
        finger = self.spec.rest_finger_q if finger_q is None else finger_q
        action = np.concatenate([np.asarray(wrist_q, dtype=float), finger])
        q = self.targets(action)
        engine.set_joint_state(self.name, q, np.zeros(self.n_joints))
        engine.set_joint_drive_targets(self.name, q)

    # -- state ---------------------------------------------------------------------------------
    def wrist_pose(self, engine: Engine) -> Pose:
        """World pose of the palm frame (read from the engine)."""
        return engine.get_link_pose(self.name, self.spec.palm_link)

    def wrist_pose_of_action(self, action: np.ndarray) -> Pose:
        """World palm pose an action's wrist targets ask for (eq. 1 of ``hand_specs``)."""
        return self.mount * wrist_pose_from_q(action[:6])

    def wrist_q(self, palm_world: Pose, q_ref=None) -> np.ndarray:
        """Wrist joint targets (6,) that put the palm at world pose ``palm_world``, the Euler
        solution nearest ``q_ref`` (6,) (continuous target sequences)."""
        return wrist_q_from_pose(self.mount.inv() * palm_world, q_ref)


def _urdf_limits(path, joints: list[str]) -> tuple[np.ndarray, np.ndarray]:
    """``(lower, upper)`` of ``joints`` from the URDF's ``<limit>`` tags."""
    import xml.etree.ElementTree as ET

    by_name = {j.get("name"): j for j in ET.parse(str(path)).getroot().findall("joint")}
    low, high = [], []
    for name in joints:
        lim = by_name[name].find("limit")
        low.append(float(lim.get("lower")))
        high.append(float(lim.get("upper")))
    return np.array(low), np.array(high)
