"""Robots, picked by name by a task, as ManiSkill's agents are.

Each robot is one object that bundles what it is — its URDF, its controller's configuration and
the controller's model — in one module per robot; the control laws it runs are functions of state
and target in ``resbench.tasks.control``:

=========  =====================================================================  ==================================
name       object                                                                 control law
=========  =====================================================================  ==================================
panda      :class:`resbench.tasks.robots.panda.PandaRobot` (7-DoF arm + held block)  Cartesian impedance, 1 kHz torques
allegro    :class:`resbench.tasks.robots.hand.HandRobot` (16 joints, floating wrist)  joint PD on the engine's drives
inspire    :class:`resbench.tasks.robots.hand.HandRobot` (6 actuated, 12 with mimic)  joint PD + mimic coupling
=========  =====================================================================  ==================================

Beside them: ``assets`` (the mani-skill wheel's files, mesh conversion, the cache), ``model``
(the controller's pinocchio model), ``hand_specs`` (what each hand is) and ``hand_urdf`` (a
hand's derived floating-wrist URDF).

``make_robot(robot, **options)`` imports the robot's module only when it is asked for (the Panda's
pulls in pinocchio, a hand's does not).
"""

from __future__ import annotations

ROBOTS = ("panda", "allegro", "inspire")


def make_robot(robot: str, **options):
    """The robot named ``robot`` (see the table above), built with its class's keyword
    ``options`` (``name`` is the articulation's name in the engine)."""
    if robot == "panda":
        from resbench.tasks.robots.panda import PandaRobot
        return PandaRobot(**options)
    if robot in ("allegro", "inspire"):
        from resbench.tasks.robots.hand import HandRobot
        return HandRobot(robot, **options)
    raise ValueError(f"unknown robot {robot!r}; the robots are {', '.join(ROBOTS)}")
