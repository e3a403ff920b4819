"""Floating-wrist dexterous hands (Allegro, Inspire): what each hand is, and the floating wrist's
kinematics.

A :class:`HandSpec` names a hand's source URDF, its palm and fingertip links, its actuated and
coupled joints and its SI drive gains; :func:`hand_spec` looks one up by name. The URDF the
engines load is derived from the source once (``resbench.tasks.robots.hand_urdf``); the robot
object that loads and drives it is ``resbench.tasks.robots.hand.HandRobot``.

Sources, from the installed mani-skill wheel (nothing is downloaded):

- ``allegro``: ``mani_skill/assets/robots/allegro/allegro_hand_right.urdf`` (right hand, 16 joints);
- ``inspire``: ``mani_skill/assets/robots/inspire_hand/RH56DFX-2LR/urdf/inspire_hand_right.urdf``
  (RH56DFX-2R with its wrist, the right hand named by the folder's README; 6 actuated joints and
  6 coupled ones).

**The floating wrist is six URDF joints**, ``world_mount -> wrist_x -> wrist_y -> wrist_z ->
wrist_roll -> wrist_pitch -> wrist_yaw -> palm`` (3 prismatic along the mount's x, y, z, then 3
revolute about the successive x, y', z'' axes), loaded with ``fixed_base=True``; not a driven
free base. Then both engines drive the wrist with the same joint drives and the same SI gains as
the fingers, the wrist pose is part of the joint state (observations, snapshots, resets by
``set_joint_state``), and no engine-specific constraint API (PyBullet ``createConstraint``,
SAPIEN ``create_drive``) is needed. The palm pose in the mount frame (``base_pose`` of
``load_urdf``) is exactly the wrist joint vector ``(x, y, z, roll, pitch, yaw)``:

    p = (x, y, z),    R = Rx(roll) · Ry(pitch) · Rz(yaw)                              (1)

(intrinsic x-y'-z'' Euler angles, scipy ``Rotation.from_euler("XYZ", ...)``; this is *not* the
URDF ``rpy`` convention ``Rz Ry Rx``). :func:`wrist_pose_from_q` / :func:`wrist_q_from_pose`
convert. Caveat: (1) is singular at ``pitch = ±90°`` (roll and yaw axes aligned: the palm's z
axis along the mount's ±x); near it a small orientation change needs large roll/yaw motions, so
choose the mount pose (``base_pose``) such that a task's palm orientations stay well away from
it. The revolute wrist limits are ±2π so that targets can be unwrapped continuously.
"""

from __future__ import annotations

import difflib
import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from resbench.tasks.geometry import Pose, axis_rotation, matrix_to_quat, quat_to_matrix

#: The six floating-wrist joints, in URDF (= joint-array) order.
WRIST_JOINTS = ("wrist_x", "wrist_y", "wrist_z", "wrist_roll", "wrist_pitch", "wrist_yaw")


class UnknownHandError(KeyError):
    """A hand name that is not in :data:`HANDS`."""

    def __str__(self) -> str:  # KeyError would print the repr of its message
        return str(self.args[0])


@dataclass(frozen=True)
class HandSpec:
    """A floating-wrist dexterous hand: its derivation from the source URDF and its drives.

    Joint arrays of the loaded hand follow :func:`hand_joint_names`:
    ``wrist_joints + all_finger_joints``. Gains are SI and meant for the engines' own (implicit)
    joint drives: ``tau = kp (q* - q) - kd qd`` clipped to ``±force_limit``.
    """

    name: str
    """Hand id, a key of :data:`HANDS` (``"allegro"`` | ``"inspire"``)."""
    source_urdf: str
    """Source URDF relative to ``mani_skill/assets/robots``."""
    palm_link: str
    """Link whose frame is the hand's wrist pose: the child of ``wrist_yaw``, root of the hand."""
    fingertip_links: tuple[str, ...]
    """Fingertip link names, thumb first."""
    finger_joints: tuple[str, ...]
    """Actuated finger joints (the policy's finger action), in URDF order."""
    all_finger_joints: tuple[str, ...]
    """Every movable finger joint, leaders and mimic followers, in URDF order."""
    mimic: tuple[tuple[str, str, float, float], ...]
    """Coupled joints ``(follower, leader, multiplier, offset)``: ``q_f = multiplier q_l +
    offset`` with ``leader`` in :attr:`finger_joints` (chains resolved). Empty for Allegro."""
    frozen_joints: tuple[str, ...]
    """Movable source joints welded at ``q = 0`` in the derived URDF."""
    finger_kp: float
    """Stiffness of every finger joint (leaders and followers), N·m/rad."""
    finger_kd: float
    """Damping of every finger joint, N·m·s/rad."""
    finger_force_limit: float
    """Torque limit of every finger joint drive, N·m."""
    wrist_kp_lin: float
    """Stiffness of the prismatic wrist joints, N/m."""
    wrist_kd_lin: float
    """Damping of the prismatic wrist joints, N·s/m."""
    wrist_force_limit_lin: float
    """Force limit of the prismatic wrist joints, N."""
    wrist_kp_ang: float
    """Stiffness of the revolute wrist joints, N·m/rad."""
    wrist_kd_ang: float
    """Damping of the revolute wrist joints, N·m·s/rad."""
    wrist_force_limit_ang: float
    """Torque limit of the revolute wrist joints, N·m."""
    rest_finger_q: tuple[float, ...]
    """Open-hand rest pose of :attr:`finger_joints`, rad (followers: :meth:`full_finger_q`)."""
    wrist_joints: tuple[str, ...] = field(default=WRIST_JOINTS)
    """The six floating-wrist joints: prismatic x, y, z, then revolute roll, pitch, yaw (eq. 1
    of the module docstring)."""

    def __post_init__(self) -> None:
        for attr in ("fingertip_links", "finger_joints", "all_finger_joints", "frozen_joints",
                     "wrist_joints"):
            object.__setattr__(self, attr, tuple(str(x) for x in getattr(self, attr)))
        object.__setattr__(self, "mimic", tuple(
            (str(f), str(lead), float(m), float(o)) for f, lead, m, o in self.mimic))
        object.__setattr__(self, "rest_finger_q", tuple(float(x) for x in self.rest_finger_q))
        if len(self.wrist_joints) != 6:
            raise ValueError(f"hand {self.name!r}: wrist_joints needs 6 names (x, y, z, roll, "
                             f"pitch, yaw), got {self.wrist_joints}")
        if not self.fingertip_links:
            raise ValueError(f"hand {self.name!r}: fingertip_links is empty")
        missing = [j for j in self.finger_joints if j not in self.all_finger_joints]
        if missing:
            raise ValueError(f"hand {self.name!r}: finger_joints {missing} are not in "
                             "all_finger_joints")
        followers = [f for f, _, _, _ in self.mimic]
        expected = [j for j in self.all_finger_joints if j not in self.finger_joints]
        if sorted(followers) != sorted(expected):
            raise ValueError(f"hand {self.name!r}: the mimic followers {followers} must be "
                             f"exactly the non-actuated finger joints {expected}")
        bad_leaders = [lead for _, lead, _, _ in self.mimic if lead not in self.finger_joints]
        if bad_leaders:
            raise ValueError(f"hand {self.name!r}: mimic leaders {bad_leaders} are not actuated "
                             "finger joints (resolve chains to an actuated joint)")
        if len(self.rest_finger_q) != len(self.finger_joints):
            raise ValueError(f"hand {self.name!r}: rest_finger_q has {len(self.rest_finger_q)} "
                             f"values for {len(self.finger_joints)} finger_joints")
        for attr in ("finger_kp", "finger_kd", "finger_force_limit", "wrist_kp_lin",
                     "wrist_kd_lin", "wrist_force_limit_lin", "wrist_kp_ang", "wrist_kd_ang",
                     "wrist_force_limit_ang"):
            value = getattr(self, attr)
            if not value >= 0:
                raise ValueError(f"hand {self.name!r}: {attr} must be >= 0 (SI), got {value}")

    @property
    def joint_names(self) -> tuple[str, ...]:
        """All movable joints of the derived URDF: ``wrist_joints + all_finger_joints``."""
        return self.wrist_joints + self.all_finger_joints

    @property
    def rest_q(self) -> np.ndarray:
        """(6 + len(all_finger_joints),) rest configuration: wrist at 0, fingers at rest."""
        return np.concatenate([np.zeros(6), self.full_finger_q(self.rest_finger_q)])

    def full_finger_q(self, q) -> np.ndarray:
        """Actuated finger positions ``(..., len(finger_joints))`` -> all finger joints
        ``(..., len(all_finger_joints))``, followers set by :attr:`mimic`."""
        q = np.asarray(q, dtype=float)
        if q.shape[-1:] != (len(self.finger_joints),):
            raise ValueError(f"hand {self.name!r}: expected (..., {len(self.finger_joints)}) "
                             f"actuated finger positions, got shape {q.shape}")
        out = np.zeros(q.shape[:-1] + (len(self.all_finger_joints),))
        col = {j: i for i, j in enumerate(self.all_finger_joints)}
        act = {j: i for i, j in enumerate(self.finger_joints)}
        for j, i in act.items():
            out[..., col[j]] = q[..., i]
        for follower, leader, mult, off in self.mimic:
            out[..., col[follower]] = mult * q[..., act[leader]] + off
        return out

    def drive_gains(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(kp, kd, force_limit)``, each (len(joint_names),) in :attr:`joint_names` order:
        linear wrist (N/m, N·s/m, N), angular wrist (N·m/rad, N·m·s/rad, N·m), fingers."""
        n = len(self.all_finger_joints)

        def vec(lin: float, ang: float, finger: float) -> np.ndarray:
            return np.concatenate([np.full(3, lin), np.full(3, ang), np.full(n, finger)])

        return (vec(self.wrist_kp_lin, self.wrist_kp_ang, self.finger_kp),
                vec(self.wrist_kd_lin, self.wrist_kd_ang, self.finger_kd),
                vec(self.wrist_force_limit_lin, self.wrist_force_limit_ang, self.finger_force_limit))


# ----------------------------------------------------------------------------------- hands
_ALLEGRO_JOINTS = tuple(f"joint_{i}.0" for i in range(16))


def allegro() -> HandSpec:
    """Wonik Allegro hand v4, right (16 joints: index 0-3, middle 4-7, ring 8-11, thumb 12-15).

    Moving mass 0.974 kg (the file's link masses). Gains, from the joint-space inertia at the
    rest pose (pinocchio CRBA on the derived URDF): MCP flexion ≈ 5-6e-4 kg·m², thumb rotation
    (``joint_12.0``) 1e-3, middle links ≈ 1e-4, distal links and knuckles 1-4e-5.
    ``kp = 3 N·m/rad`` is 11 Hz at the MCP; ``kd = 0.1`` gives ζ ≈ 1.2 there and 0.9 on the
    thumb rotation, and over-damps the light joints (time constant kd / kp = 33 ms). Force limit
    0.7 N·m, the Allegro's rated joint torque (≈ 7 N at a fingertip). Measured step response
    (PyBullet, explicit PD at dt = 5e-5 s, gravity on, rest -> mid-range on every joint at once,
    wrist on its own drives): overshoot ≤ 4 %, 90 % rise 70-85 ms (torque-limited), steady
    error ≤ 0.018 rad (gravity, max 0.09 N·m). ManiSkill's stiffness 400 / damping 10 would be
    ≈ 800 rad/s on these links: a stiff drive that only PhysX's implicit integration makes
    work, not a model of the hand. Wrist: largest inertia about the palm 0.011 kg·m² (roll),
    worst gravity torque 0.77 N·m (centre of mass 8 cm along the fingers), see
    :func:`_wrist_gains`; measured: ≤ 11 % overshoot on ``wrist_pitch`` (coupled to the
    translation through that offset), 90 % rise 65-90 ms.
    """
    return HandSpec(
        name="allegro",
        source_urdf="allegro/allegro_hand_right.urdf",
        palm_link="palm",
        fingertip_links=("link_15.0_tip", "link_3.0_tip", "link_7.0_tip", "link_11.0_tip"),
        finger_joints=_ALLEGRO_JOINTS,
        all_finger_joints=_ALLEGRO_JOINTS,
        mimic=(),
        frozen_joints=(),
        finger_kp=3.0,
        finger_kd=0.1,
        finger_force_limit=0.7,
        **_wrist_gains(mass=0.974, inertia=0.011, kp_lin=2000.0, kp_ang=40.0),
        # flat open hand; the thumb's rotation joint_12.0 has lower limit 0.263 rad
        rest_finger_q=(0.0,) * 12 + (0.3, 0.0, 0.0, 0.0),
    )


def inspire() -> HandSpec:
    """Inspire RH56DFX-2R, right (6 actuated joints; each finger's PIP and the thumb's MCP/IP
    follow by linkage, as ``<mimic>``).

    Moving mass 0.345 kg (file masses, including the 65 g wrist stub). Its fingers are an order
    of magnitude lighter than the Allegro's (CRBA at rest, every follower a separate joint):
    thumb CMC ≈ 8.5e-5 kg·m², MCP 1.1-1.7e-5, PIP 1.5-3.2e-6, thumb IP 6e-7.
    ``kp = 0.5 N·m/rad`` (12 Hz at the thumb CMC, 29 Hz at the MCP; gravity torque ≤ 0.016 N·m),
    ``kd = 0.015`` (ζ ≈ 1.1 at the CMC, 2.7 at the MCP; kd / kp = 30 ms on the lightest
    joints), force limit 1 N·m (the source's ``effort``; ≈ 10 N at a fingertip, the order of
    the hand's rated grip force). The controller drives the followers with the same gains
    towards their :attr:`HandSpec.mimic` targets. Measured step response (as for
    :func:`allegro`, dt = 2e-5 s): overshoot ≤ 5 %, 90 % rise 40-70 ms, steady error ≤ 0.018
    rad. Wrist: largest inertia 2.0e-3 kg·m² (yaw), worst gravity torque 0.15 N·m, see
    :func:`_wrist_gains`; measured: no overshoot, 90 % rise 55-135 ms.
    """
    p = "right_hand_"
    return HandSpec(
        name="inspire",
        source_urdf="inspire_hand/RH56DFX-2LR/urdf/inspire_hand_right.urdf",
        palm_link=p + "hand_base_link",
        fingertip_links=tuple(p + f + "_tip" for f in ("thumb", "index", "middle", "ring", "pinky")),
        finger_joints=tuple(p + j for j in (
            "thumb_CMC_yaw_joint", "thumb_CMC_pitch_joint", "index_MCP_joint", "middle_MCP_joint",
            "ring_MCP_joint", "pinky_MCP_joint")),
        all_finger_joints=tuple(p + j for j in (
            "thumb_CMC_yaw_joint", "thumb_CMC_pitch_joint", "thumb_MCP_joint", "thumb_IP_joint",
            "index_MCP_joint", "index_PIP_joint", "middle_MCP_joint", "middle_PIP_joint",
            "ring_MCP_joint", "ring_PIP_joint", "pinky_MCP_joint", "pinky_PIP_joint")),
        mimic=(
            (p + "thumb_MCP_joint", p + "thumb_CMC_pitch_joint", 4.0 / 3.0, -0.08144869842640205),
            # source: IP mimics MCP (x 0.5); composed: 0.5 (4/3 q - 0.0814...) = 2/3 q - 0.0407...
            (p + "thumb_IP_joint", p + "thumb_CMC_pitch_joint", 2.0 / 3.0, -0.040724349213201026),
            *((p + f + "_PIP_joint", p + f + "_MCP_joint", 1.06399, -0.16734800000000002)
              for f in ("index", "middle", "ring", "pinky")),
        ),
        frozen_joints=(p + "wrist_pitch_joint", p + "wrist_yaw_joint"),
        finger_kp=0.5,
        finger_kd=0.015,
        finger_force_limit=1.0,
        **_wrist_gains(mass=0.345, inertia=2.0e-3, kp_lin=700.0, kp_ang=10.0),
        rest_finger_q=(0.0,) * 6,  # every actuated joint's open end (upper limit 0)
    )


def _wrist_gains(mass: float, inertia: float, kp_lin: float, kp_ang: float) -> dict[str, float]:
    """Wrist drive gains of a hand of ``mass`` kg whose largest rotational inertia about the
    palm (joint-space, rest pose) is ``inertia`` kg·m²: the given stiffnesses, critical
    dampings ``kd = 2 sqrt(kp m)`` / ``2 sqrt(kp I)``, limits 100 N and 10 N·m (a robot wrist's
    order, ≥ 10x the hand's weight and gravity torque).

    ``kp_lin = m ω²`` with ω ≈ 45 rad/s (7 Hz) for both hands, so the gravity sag without the
    feed-forward ``m g`` on ``wrist_z`` (which carries the whole hand at any orientation while
    the mount is upright) is ``g / ω² ≈ 5 mm``; ``kp_ang`` keeps the sag under the worst-case
    gravity torque on ``wrist_roll``/``wrist_pitch`` near 1°.
    """
    return dict(
        wrist_kp_lin=kp_lin, wrist_kd_lin=round(2.0 * math.sqrt(kp_lin * mass), 1),
        wrist_force_limit_lin=100.0,
        wrist_kp_ang=kp_ang, wrist_kd_ang=round(2.0 * math.sqrt(kp_ang * inertia), 3),
        wrist_force_limit_ang=10.0,
    )


#: Hand factories by name.
HANDS: dict[str, Callable[[], HandSpec]] = {"allegro": allegro, "inspire": inspire}


def hand_spec(name: str) -> HandSpec:
    """The :class:`HandSpec` of ``name``; :class:`UnknownHandError` (naming close and valid
    names) if there is none."""
    try:
        factory = HANDS[name]
    except (KeyError, TypeError):
        close = difflib.get_close_matches(str(name).lower(), list(HANDS), n=2, cutoff=0.5)
        hint = f" Did you mean {' or '.join(repr(c) for c in close)}?" if close else ""
        raise UnknownHandError(
            f"unknown hand {name!r}.{hint} Available hands: {', '.join(HANDS)}.") from None
    return factory()


def hand_joint_names(spec: HandSpec) -> list[str]:
    """Movable joints of :func:`hand_urdf` ``(spec)`` in URDF order (``engine.joint_names``):
    the 6 wrist joints, then every finger joint (leaders and followers)."""
    return list(spec.joint_names)


# ------------------------------------------------------------------------ wrist conversions
def wrist_pose_from_q(q_wrist) -> Pose:
    """Palm pose in the mount frame from the 6 wrist joint values (eq. 1 of the module doc)."""
    x, y, z, roll, pitch, yaw = np.asarray(q_wrist, dtype=float).reshape(6)
    r = axis_rotation(0, roll) @ axis_rotation(1, pitch) @ axis_rotation(2, yaw)
    return Pose(np.array([x, y, z]), matrix_to_quat(r))


def wrist_q_from_pose(pose: Pose, q_ref=None) -> np.ndarray:
    """The 6 wrist joint values (m, rad) that put the palm at ``pose`` (mount frame).

    Eq. 1 has two solutions, ``(r, p, y)`` and ``(r + π, π - p, y + π)``; each angle is shifted
    by multiples of 2π to lie nearest ``q_ref[3:]`` (default 0) and the solution nearer to it is
    returned, so a target sequence is continuous. At ``pitch = ±π/2`` only ``roll ∓ yaw`` is
    determined; ``yaw`` is then kept at its reference value.
    """
    ref = np.zeros(3) if q_ref is None else np.asarray(q_ref, dtype=float).reshape(6)[3:]
    m = quat_to_matrix(np.asarray(pose.q, dtype=float))
    # R = Rx(r) Ry(p) Rz(y):  R[0,2] = sin p,  R[1,2] = -sin r cos p,  R[2,2] = cos r cos p,
    #                         R[0,1] = -cos p sin y,  R[0,0] = cos p cos y
    pitch = math.asin(max(-1.0, min(1.0, m[0, 2])))
    if math.hypot(m[0, 0], m[0, 1]) > 1e-9:
        candidates = [(math.atan2(-m[1, 2], m[2, 2]), pitch, math.atan2(-m[0, 1], m[0, 0]))]
        r, p, y = candidates[0]
        candidates.append((r + math.pi, math.pi - p, y + math.pi))
    else:  # gimbal lock: R = Rx(r ± y) Ry(±π/2); keep yaw at its reference
        y = ref[2]
        r = math.atan2(m[2, 1], m[1, 1]) - (y if pitch > 0 else -y)
        candidates = [(r, pitch, y)]
    best = None
    for cand in candidates:
        a = np.asarray(cand) + 2.0 * math.pi * np.round((ref - np.asarray(cand)) / (2.0 * math.pi))
        if best is None or np.sum((a - ref) ** 2) < np.sum((best - ref) ** 2):
            best = a
    return np.concatenate([np.asarray(pose.p, dtype=float).reshape(3), best])

