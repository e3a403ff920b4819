"""Scripted teacher of ``test-tube-rack``: a wrist-waypoint planner with finger synergies.

Privileged state: the tube's pose (world), the target hole and the tube's reference
trajectory (``TestTubeRackTask.reference``). The grasp is a *side pinch*: the tube's axis
along the palm's y axis (thumb side up, fingers horizontal), the tube held between the
thumb's tip and the middle fingertip, which meet from the two sides along the palm's z; index
and ring fingers stay straight, in the palm's plane. In the palm frame the tube's axis passes
through ``g = (grasp_x, 0, GRASP_Z)`` at height ``h`` above the tube's bottom, so the palm pose
that holds the tube with its bottom centre at ``p`` is (world axes)::

    palm(p) = (p + h e_z − R g, R),   R = Exp(ρ) R(ψ),   R(ψ) = [d(ψ), e_z, d(ψ) × e_z]  (1)

with ``d(ψ)`` the horizontal approach direction at yaw ψ (the palm's normal) and ``ρ`` a
rotation vector (world axes) that turns the hand about the grasp point (the tilt correction).

Plan, phase by phase (times from the task's ``phase_times``; ``t_l`` the lift's start):

- approach (t < 0.55 s): from the start pose to the pre-grasp pose (smooth step, slerp), the
  fingers from rest to the pre-grasp synergy (thumb swung in front of the palm, pointing along
  its normal below the tube; fingers straight);
- in (0.55 … 0.85 s): into the grasp pose (1) at the tube's start, ρ = 0 — strategy ``side``:
  from ``PRE_SIDE`` behind it along −d (horizontal approach); ``above``: from ``PRE_ABOVE``
  above it, straight down along the tube's axis;
- close (0.85 s … t_l − 0.1 s): the fingers to the grasp synergy, whose targets lie past the
  contact (the drives' position error is the squeeze, ≈ 3-4 N per fingertip);
- lift, carry, lower, hold (t ≥ t_l): the palm follows (1) at the reference ``p_ref(t + lead)``
  plus two closed-loop corrections from the tube's measured pose, integrated once per step
  until the tube's bottom is below the rack's top + ``FREEZE_MARGIN`` during the lowering
  (then the hole's walls hold it, and integrating against them only tilts it):

      c_k = clip(c_{k−1} + K_POS (p_ref(t) − p),  ±3 cm)          position (the bottom centre)
      ρ_k = clip(ρ_{k−1} + K_ROT (a × e_z),  ±MAX_ROT)             tilt (a: the tube's axis)

The tube is never released: the task does not require it (see its success conditions).

Strategies (multimodality), sampled per episode by the collector: ``side`` (horizontal
approach) and ``above`` (vertical approach). Per episode the teacher also draws the grasp
height ``h`` ∈ [7.6, 8.2] cm, the approach yaw ψ ∈ ±0.15 rad and the lead ∈ [0.03, 0.08] s
from its generator.

Per engine (``GRASP_X``): the depth of the pinch in front of the palm, 10.0 cm on PyBullet and
11.0 cm on SAPIEN. Bullet's point contacts give the pinch no torsional friction (the tube
swivels freely about the line through the two fingertips) and PhysX's patch contacts do; each
engine's depth was the best of 10.0 / 10.5 / 11.0 cm in a 30-episode sweep at noise 0
(PyBullet 30 / 8 / 14 successes, SAPIEN 12 / 23 / 30).

Allegro only: the synergies and ``g`` are the Allegro's.
"""

from __future__ import annotations


import numpy as np

from resbench.tasks.demos.teacher import AllegroTeacher, check_strategy, smoothstep
from resbench.tasks.geometry import Pose, quat_exp, quat_mul, quat_rotate, quat_slerp
from resbench.tasks.test_tube_rack import TestTubeRackTask, side_grasp_quat

GRASP_X = {"pybullet": 0.100, "sapien": 0.110}
"""Depth of the tube's axis in front of the palm at the grasp (m), per engine (see above; an
engine not listed gets SAPIEN's)."""
GRASP_Z = 0.050
"""Position of the tube's axis along the fingers at the grasp (m)."""
PRE_SIDE, PRE_ABOVE = 0.07, 0.09
"""Pre-grasp clearance: behind the grasp pose along −d / above it (m)."""
K_POS, K_ROT, MAX_ROT = 0.3, 0.3, 0.6
"""Integral gains of the position and tilt corrections (per step) and the largest turn of
the hand about each world axis (rad)."""
FREEZE_MARGIN = 0.01
"""The corrections stop when the tube's bottom is this far above the rack's top (m)."""
APPROACH_END, IN_END = 0.55, 0.85
"""End of the approach and of the move into the grasp pose (s)."""
#: Finger synergies (16 joint targets: index 0-3, middle 4-7, ring 8-11, thumb 12-15).
PREGRASP = np.array([0.0] * 12 + [1.4, 0.0, 0.0, 0.0])
GRASP = np.array([0.0, 0.0, 0.0, 0.0,  0.0, 1.35, 0.9, 0.5,  0.0, 0.0, 0.0, 0.0,
                  1.4, 1.0, 0.6, 0.45])



class TestTubeRackTeacher(AllegroTeacher):
    """The scripted teacher of :class:`~resbench.tasks.test_tube_rack.TestTubeRackTask`."""

    __test__ = False  # not a pytest test class
    strategies = ("side", "above")

    def reset(self, env, strategy: str, rng: np.random.Generator) -> None:
        self.strategy = check_strategy(self, strategy)
        self.h = float(rng.uniform(0.076, 0.082))
        self.yaw = float(rng.uniform(-0.15, 0.15))
        self.lead = float(rng.uniform(0.03, 0.08))
        self.q_grasp = side_grasp_quat(self.yaw)
        self.grasp_x = GRASP_X.get(env.engine.name, GRASP_X["sapien"])
        robot = self.task.robot
        self.start = robot.wrist_pose(env.engine)
        self.q_prev = env.engine.get_joint_state(robot.name)[0][:6].copy()
        self.correction = np.zeros(3)
        self.rot_correction = np.zeros(3)
        self.tube0 = self.task.tube_pose(env.engine).p.copy()

    def _palm(self, p_tube: np.ndarray, rot=None) -> Pose:
        """Eq. (1): the palm pose holding the tube whose bottom centre is at ``p_tube``, the
        hand turned by the rotation vector ``rot`` (ρ, world axes, rad) about the grasp point."""
        q = self.q_grasp if rot is None else quat_mul(quat_exp(np.asarray(rot)), self.q_grasp)
        g = np.array([self.grasp_x, 0.0, GRASP_Z])
        axis = p_tube + np.array([0.0, 0.0, self.h])
        return Pose(axis - quat_rotate(q, g), q)

    def act(self, env, step: int) -> np.ndarray:
        c = self.task.config
        t = step / c.policy_hz
        t_l = c.phase_times[0]
        grasp = self._palm(self.tube0)
        d = quat_rotate(self.q_grasp, np.array([1.0, 0, 0]))
        if self.strategy == "side":
            pre = Pose(grasp.p - PRE_SIDE * d, grasp.q)
        else:
            pre = Pose(grasp.p + np.array([0, 0, PRE_ABOVE]), grasp.q)
        fingers = PREGRASP
        if t < APPROACH_END:
            s = smoothstep((t + 1.0 / c.policy_hz) / APPROACH_END)
            pose = Pose(self.start.p + s * (pre.p - self.start.p), quat_slerp(self.start.q, pre.q, s))
            rest = np.asarray(self.task.robot.spec.rest_finger_q)
            fingers = rest + s * (PREGRASP - rest)
        elif t < IN_END:
            s = smoothstep((t + 1.0 / c.policy_hz - APPROACH_END) / (IN_END - APPROACH_END))
            pose = Pose(pre.p + s * (grasp.p - pre.p), grasp.q)
        elif t < t_l:
            s = smoothstep((t + 1.0 / c.policy_hz - IN_END) / (t_l - IN_END - 0.1))
            pose = grasp
            fingers = PREGRASP + s * (GRASP - PREGRASP)
        else:
            tube = self.task.tube_pose(env.engine)
            ref_now, _ = self.task.reference(t)
            ref, _ = self.task.reference(t + self.lead)
            entered = (t >= c.phase_times[2] and
                       tube.p[2] < self.task.hole_world[2] + c.rack_height + FREEZE_MARGIN)
            k_pos, k_rot = (0.0, 0.0) if entered else (K_POS, K_ROT)
            self.correction = np.clip(self.correction + k_pos * (ref_now - tube.p), -0.03, 0.03)
            axis = quat_rotate(tube.q, np.array([0.0, 0.0, 1.0]))
            e_rot = np.cross(axis, np.array([0.0, 0.0, 1.0]))
            self.rot_correction = np.clip(self.rot_correction + k_rot * e_rot, -MAX_ROT, MAX_ROT)
            pose = self._palm(ref + self.correction, self.rot_correction)
            fingers = GRASP
        q = self.task.robot.wrist_q(pose, self.q_prev)
        self.q_prev = q
        return np.concatenate([q, fingers]).astype(np.float32)



def make_teacher(task: TestTubeRackTask) -> TestTubeRackTeacher:
    """Teacher factory (the registry's ``teacher_entry_point``)."""
    return TestTubeRackTeacher(task)
