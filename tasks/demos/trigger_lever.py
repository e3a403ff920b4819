"""Scripted teacher of ``trigger-lever``: a wrist-waypoint planner with two finger synergies.

Privileged state: the lever's pose and the reference profile (the angle itself is not read:
the plan is open loop in θ, closed only through the contact). The plan, in the *bar frame*
B(θ) (origin on the hinge, the bar along its z axis, tilted by θ)::

    contact point   c_B   = (thickness / 2 + gap, 0, h)           # on the bar's back face
    palm pose       P_B   = (c_B − R_s o_s, R_s)                  # strategy s: R_s, o_s below
    world palm      P_W   = T_world_lever · T_lever_bar(θ_cmd) · P_B

- approach (t < 0.55 s): from the start pose to ``gap = 3 cm`` behind the bar at θ = 0
  (smooth-step in position, slerp in orientation); then (until the rise starts) in to
  ``gap = −push`` (a few mm into the bar, so the wrist's spring presses the hand on it);
- pull and return: ``θ_cmd(t) = θ_ref(t + lead)`` (the lead compensates the wrist drive's lag);
- release (t ≥ end of the return): the hand backs off to ``gap = 6 cm``.

Strategies (multimodality), sampled per episode by the collector:
- ``palm``: flat hand, fingers up, palm on the bar at height h ∈ [0.09, 0.11] m;
- ``fingertips``: hand horizontal, fingers pointing at the bar, palm down; the middle
  fingertip pushes at h ∈ [0.12, 0.14] m.
Per episode the teacher also draws the lead ∈ [0.03, 0.08] s and the push ∈ [0, 1] mm from its
generator (speed and force variations within a strategy).

Allegro only: the contact offsets ``o_s`` are the Allegro's palm surface and its middle
fingertip (21.4 cm along the fingers, by ray casts on the collision shapes). The palm's is
1.37 cm in front of the ``palm`` frame: ray casts give 1.17 cm, but pressing the bar at that
offset already tilts it by 0.02 rad before the pull on both engines (2 mm deeper contact), so
the offset is calibrated by contact. A push of 2–4 mm doubled the tracking error (0.06 vs 0.03
rad over 8 episodes).
"""

from __future__ import annotations


import numpy as np

from resbench.tasks.demos.teacher import AllegroTeacher, check_strategy, smoothstep
from resbench.tasks.geometry import Pose, matrix_to_quat, quat_exp, quat_slerp
from resbench.tasks.trigger_lever import TriggerLeverTask, reference_angle

#: Palm orientation in the bar frame and contact point in the palm frame, per strategy.
_PALM_R = np.array([[-1.0, 0, 0], [0, -1.0, 0], [0, 0, 1.0]])           # Rz(π): palm faces −x
_TIPS_R = np.array([[0.0, 0, -1.0], [0, -1.0, 0], [-1.0, 0, 0]])          # fingers −x, palm down
STRATEGY_GEOMETRY = {
    "palm": (_PALM_R, np.array([0.0137, 0.0, 0.02]), (0.09, 0.11)),
    "fingertips": (_TIPS_R, np.array([0.0, 0.0, 0.2142]), (0.12, 0.14)),
}
TEACHER_VERSION = 2
"""Bumped when the plan changes (part of the teacher-dataset cache key)."""
APPROACH_END = 0.55
"""End of the approach above/behind the bar (s)."""
PRE_GAP, RELEASE_GAP = 0.03, 0.06
"""Clearance behind the bar before contact and after the release (m)."""




class TriggerLeverTeacher(AllegroTeacher):
    """The scripted teacher of :class:`~resbench.tasks.trigger_lever.TriggerLeverTask`."""

    strategies = ("palm", "fingertips")

    def reset(self, env, strategy: str, rng: np.random.Generator) -> None:
        self.strategy = check_strategy(self, strategy)
        r, self.o_c, h_range = STRATEGY_GEOMETRY[strategy]
        self.q_pb = matrix_to_quat(r)
        self.h = float(rng.uniform(*h_range))
        self.lead = float(rng.uniform(0.03, 0.08))
        self.push = float(rng.uniform(0.0, 0.001))
        robot = self.task.robot
        self.start = robot.wrist_pose(env.engine)
        self.q_prev = env.engine.get_joint_state(robot.name)[0][:6].copy()
        self.fingers = np.asarray(robot.spec.rest_finger_q, dtype=float)

    def _palm_world(self, theta: float, gap: float) -> Pose:
        c = self.task.config
        bar = Pose(np.array([0.0, 0.0, c.pivot_height]), quat_exp(-theta * np.array([0, 1.0, 0])))
        contact = np.array([c.bar_thickness / 2 + gap, 0.0, self.h])
        r = Pose(np.zeros(3), self.q_pb)
        palm_b = Pose(contact - r.transform_point(self.o_c), self.q_pb)
        return self.task.T_world_lever * bar * palm_b

    def act(self, env, step: int) -> np.ndarray:
        c = self.task.config
        t = step / c.policy_hz
        t0, _, _, t3 = c.profile_times
        if t < APPROACH_END:
            goal = self._palm_world(0.0, PRE_GAP)
            s = smoothstep((t + 1.0 / c.policy_hz) / APPROACH_END)
            pose = Pose(self.start.p + s * (goal.p - self.start.p), quat_slerp(self.start.q, goal.q, s))
        elif t < t0:
            s = smoothstep((t - APPROACH_END) / max(t0 - APPROACH_END - 0.1, 1e-3))
            pose = self._palm_world(0.0, PRE_GAP + s * (-self.push - PRE_GAP))
        elif t < t3:
            theta, _ = reference_angle(c, t + self.lead)
            pose = self._palm_world(theta, -self.push)
        else:
            s = smoothstep((t - t3) / 0.15)
            pose = self._palm_world(0.0, -self.push + s * (RELEASE_GAP + self.push))
        q = self.task.robot.wrist_q(pose, self.q_prev)
        self.q_prev = q
        return np.concatenate([q, self.fingers]).astype(np.float32)


def make_teacher(task: TriggerLeverTask) -> TriggerLeverTeacher:
    """Teacher factory (the registry's ``teacher_entry_point``)."""
    return TriggerLeverTeacher(task)
