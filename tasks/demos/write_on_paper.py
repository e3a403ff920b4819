"""Scripted teacher of ``write-on-paper``: a wrist-waypoint planner with finger synergies and a
closed-loop tip servo.

Privileged state: the marker's pose (read every step), the paper's pose and the reference
stroke. The grasp holds the marker *across* the fingers: its axis (vertical) along the palm's
y axis (thumb side up), in front of the palm below the knuckles at ``(x, z) = (GRASP_X, h)`` of
the palm frame, its cap at the palm's y = y_cap (≈ 6 cm: the index, middle and ring fingers all
wrap it and its tip reaches ≈ 2 cm below the ring finger). For an approach
direction φ (world yaw of the palm normal)::

    R(φ)     = [n, e_z, n × e_z],   n = (cos φ, sin φ, 0)           # palm axes in the world
    P_grasp  = (tip + (L − y_cap) e_z − R (GRASP_X, 0, h),  R)        # palm pose at the grasp

Phases (s): approach to 5 cm behind the marker along −n (smooth-step position, slerp
orientation) until ``APPROACH_END``; in to the grasp until ``REACH_END``; close the fingers
(synergy interpolated from open to closed) until ``CLOSE_END``; lift ``LIFT`` until
``LIFT_END``; carry the tip over the stroke's start, ``HOVER`` above the paper, until
``CARRY_END``; lower it onto the paper until the stroke starts; draw; hold at the end. From the
lift on, the palm target puts the *measured* tip (the marker slips and tilts in the grasp) on
the planned tip point: ``P = x_d − R t_palm + i`` with ``t_palm`` the measured tip relative to
the measured palm (in the planned palm axes R), and ``i`` the integral of the tip's horizontal
error during the stroke (0.3 per step, clipped to ±2 cm: the wrist drive's lag and the paper's
drag). The planned tip point is ``press`` (0.5–1.5 mm) below the paper's surface while
drawing, so the wrist's spring presses the marker on the paper.

Strategies (multimodality), sampled per episode by the collector:
- ``front``: approach with the palm normal along +x (φ = 0), thumb at rest (up, clear of the
  marker);
- ``side``: approach from the paper's side (+y, φ = −60°), thumb rotated and tucked in front of
  the palm (clear of the marker). The drag of the paper on the tip, along −x while drawing, then
  pushes the marker towards the curled fingertips and the palm, not out of the wrap (φ = +60°,
  from the other side, lost the marker in PyBullet).
Both wrap the index, middle and ring fingers around the marker with targets at the joints'
upper limits: the marker blocks the fingers 0.1–0.25 rad short of them, so their drives squeeze
at (or near) their 0.7 N·m limit. Per episode the teacher also draws from its generator the
grasp height h ∈ [0.065, 0.085] m, the cap's position y_cap ∈ [0.056, 0.064] m, φ's jitter
(±8°), the three fingers' abduction (±0.1 rad), the press depth ∈ [0.5, 1.5] mm and the lead of
the stroke ∈ [0, 50] ms (grasp and speed variations within a strategy).

Allegro only: the grasp geometry is the Allegro's (palm surface 1.17 cm in front of ``palm``,
knuckles 6.5–8 cm along the fingers, fingertips 20 cm).
"""

from __future__ import annotations

import math

import numpy as np

from resbench.tasks.demos.teacher import AllegroTeacher, check_strategy, smoothstep
from resbench.tasks.geometry import Pose, matrix_to_quat, quat_slerp
from resbench.tasks.write_on_paper import WriteOnPaperTask, reference_tip

APPROACH_END, REACH_END, CLOSE_END, LIFT_END, CARRY_END = 0.7, 1.0, 1.4, 1.8, 2.4
"""Ends of the teacher's phases (s); the lowering ends at the stroke's start."""
PRE_GAP, LIFT, HOVER = 0.05, 0.06, 0.02
"""Clearance behind the marker before the grasp, lift height, tip height over the paper (m)."""
GRASP_X = 0.025
"""Marker axis in front of the palm frame's origin (m, along the palm normal)."""
#: Open and closed finger targets (16,) per strategy: index, middle, ring (0-3, 4-7, 8-11), thumb.
_OPEN = np.array([0.0, 0.0, 0.0, 0.0] * 3 + [0.3, 0.0, 0.0, 0.0])
_WRAP = np.array([0.0, 1.61, 1.709, 1.618] * 3)  # the joints' upper limits
SYNERGY = {
    "front": np.concatenate([_WRAP, [0.3, 0.0, 0.0, 0.0]]),
    "side": np.concatenate([_WRAP, [1.3, 0.4, 0.6, 0.6]]),
}
APPROACH_YAW = {"front": 0.0, "side": math.radians(-60.0)}




def grasp_rotation(phi: float) -> np.ndarray:
    """Palm axes (3, 3) in the world for approach yaw φ: normal n, thumb side up, fingers n × z."""
    n = np.array([math.cos(phi), math.sin(phi), 0.0])
    z = np.array([0.0, 0.0, 1.0])
    return np.column_stack([n, z, np.cross(n, z)])


class WriteOnPaperTeacher(AllegroTeacher):
    """The scripted teacher of :class:`~resbench.tasks.write_on_paper.WriteOnPaperTask`."""

    strategies = ("front", "side")

    def reset(self, env, strategy: str, rng: np.random.Generator) -> None:
        self.strategy = check_strategy(self, strategy)
        c = self.task.config
        robot = self.task.robot
        self.phi = APPROACH_YAW[strategy] + math.radians(rng.uniform(-8.0, 8.0))
        self.r = grasp_rotation(self.phi)
        self.q_grasp = matrix_to_quat(self.r)
        self.h = float(rng.uniform(0.065, 0.085))
        self.y_cap = float(rng.uniform(0.056, 0.064))
        self.closed = SYNERGY[strategy] + np.concatenate(
            [np.tile([rng.uniform(-0.1, 0.1), 0.0, 0.0, 0.0], 3), np.zeros(4)])
        self.press = float(rng.uniform(0.0005, 0.0015))
        self.lead = float(rng.uniform(0.0, 0.05))
        pen = self.task.pen_pose(env.engine)
        axis = pen.p + np.array([0.0, 0.0, c.pen_length - self.y_cap])
        self.grasp_p = axis - self.r @ np.array([GRASP_X, 0.0, self.h])
        self.start = robot.wrist_pose(env.engine)
        self.q_prev = env.engine.get_joint_state(robot.name)[0][:6].copy()
        self.integral = np.zeros(3)
        self.tip_palm = None
        self.lift_tip = None

    def _tip_goal(self, t: float) -> np.ndarray:
        """Planned world tip point at time ``t`` from the lift on."""
        c = self.task.config
        paper = self.task.T_world_paper
        t0, _ = c.stroke_times
        start = paper.transform_point(reference_tip(c, 0.0)[0])
        hover = start + np.array([0.0, 0.0, HOVER])
        lifted = self.lift_tip + np.array([0.0, 0.0, LIFT])
        if t < LIFT_END:
            s = smoothstep((t - CLOSE_END) / (LIFT_END - CLOSE_END))
            return self.lift_tip + s * (lifted - self.lift_tip)
        if t < CARRY_END:
            s = smoothstep((t - LIFT_END) / (CARRY_END - LIFT_END))
            return lifted + s * (hover - lifted)
        if t < t0:
            s = smoothstep((t - CARRY_END) / (t0 - CARRY_END))
            return hover + s * np.array([0.0, 0.0, -HOVER - self.press])
        ref, _, _ = reference_tip(c, t + self.lead)
        return paper.transform_point(ref) - np.array([0.0, 0.0, self.press])

    def act(self, env, step: int) -> np.ndarray:
        c = self.task.config
        t = step / c.policy_hz
        dt = 1.0 / c.policy_hz
        fingers = _OPEN
        if t < APPROACH_END:
            goal = self.grasp_p - PRE_GAP * self.r[:, 0]
            s = smoothstep((t + dt) / APPROACH_END)
            pose = Pose(self.start.p + s * (goal - self.start.p),
                        quat_slerp(self.start.q, self.q_grasp, s))
        elif t < REACH_END:
            s = smoothstep((t + dt - APPROACH_END) / (REACH_END - APPROACH_END))
            pose = Pose(self.grasp_p - (1 - s) * PRE_GAP * self.r[:, 0], self.q_grasp)
        elif t < CLOSE_END:
            s = smoothstep((t + dt - REACH_END) / (CLOSE_END - REACH_END - 0.1))
            fingers = _OPEN + s * (self.closed - _OPEN)
            pose = Pose(self.grasp_p, self.q_grasp)
        else:
            fingers = self.closed
            palm = self.task.robot.wrist_pose(env.engine)
            tip = self.task.pen_pose(env.engine).p
            if self.lift_tip is None:
                self.lift_tip = tip.copy()
            tip_palm = self.r.T @ (tip - palm.p)   # measured tip in the (planned) palm axes
            goal = self._tip_goal(t + dt)
            if t >= c.stroke_times[0]:
                err = goal - tip
                err[2] = 0.0
                self.integral = np.clip(self.integral + 0.3 * err, -0.02, 0.02)
            pose = Pose(goal - self.r @ tip_palm + self.integral, self.q_grasp)
        q = self.task.robot.wrist_q(pose, self.q_prev)
        self.q_prev = q
        return np.concatenate([q, fingers]).astype(np.float32)


def make_teacher(task: WriteOnPaperTask) -> WriteOnPaperTeacher:
    """Teacher factory (the registry's ``teacher_entry_point``)."""
    return WriteOnPaperTeacher(task)
