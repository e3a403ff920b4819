"""Joint position control of a floating-wrist hand on the engines' implicit joint drives.

The policy gives position targets for the six wrist joints and the hand's *actuated* finger
joints; the law turns them into targets for every movable joint, which the engine's drives
track (``Engine.set_joint_drive_targets``) with the SI gains of the hand's spec
(``resbench.tasks.robots.hand_specs.HandSpec``, mapped to each engine by the engine module):

- mimic followers (Inspire's PIP and thumb joints) get ``q_f* = m q_l* + o`` from their
  leader's target, on both engines (PyBullet has no mimic joints; SAPIEN's are not built, so
  the coupling is the same on both): a coupled joint follows through its own drive
  (:func:`joint_targets`);
- ``wrist_z`` gets the feed-forward ``m g`` of the whole hand (it carries every moving link
  while the mount is upright), so the wrist drive's stiffness does not have to hold the hand up;
  the other joints' gravity load stays with their drives (:func:`wrist_feedforward`).

The robot object that applies this law is ``resbench.tasks.robots.hand.HandRobot``.
"""

from __future__ import annotations

import numpy as np

GRAVITY = 9.81
"""m/s², the engines' default gravity (along −z of the world)."""

WRIST_Z = 2
"""Index of ``wrist_z`` in the joint vector (wrist x, y, z, roll, pitch, yaw, then fingers)."""


def joint_targets(action: np.ndarray, n_joints: int, leader_cols: np.ndarray,
                  mimic: list[tuple[int, int, float, float]]) -> np.ndarray:
    """All-joint drive targets (n_joints,) from an action (6 + len(leader_cols),).

    ``action[:6]`` are the wrist targets (joints 0-5), ``action[6:]`` the actuated finger
    joints at positions ``leader_cols`` of the joint vector; each ``(f, l, m, o)`` of ``mimic``
    (joint positions) sets the follower ``q*[f] = m q*[l] + o`` from its leader's target.
    """
    q = np.zeros(n_joints)
    q[:6] = action[:6]
    q[leader_cols] = action[6:]
    for f, l, m, o in mimic:
        q[f] = m * q[l] + o
    return q


def wrist_feedforward(mass: float, n_joints: int) -> np.ndarray:
    """Constant joint forces (n_joints,): ``m g`` on ``wrist_z`` (N, the hand's weight carried
    while the mount is upright), 0 elsewhere."""
    tau = np.zeros(n_joints)
    tau[WRIST_Z] = mass * GRAVITY
    return tau
