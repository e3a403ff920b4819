"""Robots, picked by name by a task, as ManiSkill's agents are.

Each robot is one object that bundles its URDF, its controller and the controller's model:

=========  ==========================================================================  ==========
name       object                                                                      controller
=========  ==========================================================================  ==========
panda      :class:`resbench.tasks.control.arm.PandaRobot` (7-DoF arm + held block)      Cartesian impedance, 1 kHz torques
allegro    :class:`resbench.tasks.control.hand.HandRobot` (16 joints, floating wrist)  joint PD on the engine's drives
inspire    :class:`resbench.tasks.control.hand.HandRobot` (6 actuated, 12 with mimic)   joint PD + mimic coupling
=========  ==========================================================================  ==========

``make_robot(robot, **options)`` imports the robot's module only when it is asked for (the Panda's
pulls in pinocchio, a hand's does not).
"""

from __future__ import annotations

ROBOTS = ("panda", "allegro", "inspire")


def make_robot(robot: str, **options):
    """The robot named ``robot`` (see the table above), built with its class's keyword
    ``options`` (``name`` is the articulation's name in the engine)."""
    if robot == "panda":
        from resbench.tasks.control.arm import PandaRobot
        return PandaRobot(**options)
    if robot in ("allegro", "inspire"):
        from resbench.tasks.control.hand import HandRobot
        return HandRobot(robot, **options)
    raise ValueError(f"unknown robot {robot!r}; the robots are {', '.join(ROBOTS)}")
