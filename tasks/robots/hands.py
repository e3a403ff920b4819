"""Floating-wrist dexterous hands (Allegro, Inspire): one derived URDF read by every engine.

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

The derived URDF differs from the source as follows, and only as follows:

- a root link ``world_mount`` and the six wrist joints above; the wrist's child is the hand's
  **palm link**, made the root of the hand's tree: the fixed joints between the source root and
  the palm are reversed (origins inverted), so link frames, inertias and geometry are unchanged.
  Allegro: ManiSkill's ``palm`` frame (6.5 cm below ``base_link``, same orientation: fingers
  along +z); Inspire: ``right_hand_hand_base_link`` (fingers along +y);
- Inspire: the hand's own 2-DoF wrist (``right_hand_wrist_pitch_joint``,
  ``right_hand_wrist_yaw_joint``) is welded at 0, redundant with the floating wrist;
- every ``<dynamics>`` / ``<safety_controller>`` is removed (no engine-side joint friction or
  damping, as for the Panda); source ``<limit>`` effort/velocity values are kept, but the
  drives use :class:`HandSpec`'s force limits, and neither engine enforces the velocity limits
  (Inspire's 0.5 rad/s: its fingers close at ≈ 10 rad/s under the drives, both engines);
- links without ``<inertial>`` (the wrist's virtual links, Allegro ``palm``/``wrist``, Inspire
  fingertip frames) get ``VIRTUAL_LINK_MASS`` / ``VIRTUAL_LINK_INERTIA`` (PyBullet would give
  each 1 kg);
- inertia tensors that no rigid body of that mass and geometry can have are replaced (see
  :func:`_realizable`). PyBullet zeroes tensors that violate the triangle inequality (13
  Allegro links: "Bad inertia tensor") while SAPIEN accepts them, so the engines would
  disagree; 3 more Allegro links (``link_3.0``, ``link_4.0``, ``link_8.0``) have a moment
  larger than ``m r_max²`` (``link_4.0``/``8.0``: radius of gyration 11 cm on a 2 cm link).
  The replacement is the solid-box inertia of the link's collision bounding box at the file's
  mass, about the file's centre of mass (mass and COM unchanged). Inspire: none replaced. The
  links replaced are listed in the derived file's header;
- Inspire: ``<mimic>`` tags are kept as in the source (SAPIEN can build them; PyBullet ignores
  them; the controller couples them otherwise). ManiSkill chains the thumb (``IP`` mimics
  ``MCP`` which mimics ``CMC_pitch``); :attr:`HandSpec.mimic` gives every follower as a function
  of an *actuated* joint (the composition, checked against the source at build time);
- meshes are referenced by absolute path; ``.glb`` meshes are converted to ``.obj``
  (:func:`~resbench.tasks.robots.assets.pybullet_readable_mesh`; PyBullet cannot read glTF).
  Both engines use each collision mesh's convex hull.
"""

from __future__ import annotations

import difflib
import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from resbench.tasks.geometry import Pose, matrix_to_quat, quat_to_matrix
from resbench.tasks.robots.assets import (
    CONVERTER_VERSION,
    PYBULLET_MESH_FORMATS,
    cached_dir,
    content_hash,
    maniskill_robot_file,
    pybullet_readable_mesh,
)
from resbench.tasks.sim.base import urdf_movable_joints  # pure URDF parsing; imports no engine

#: Bump when the URDF derivation changes, so that old cache entries are not reused.
HAND_BUILDER_VERSION = "1"
#: Root link of every derived hand URDF (fixed to the world at ``load_urdf``'s ``base_pose``).
WORLD_MOUNT_LINK = "world_mount"
#: The six floating-wrist joints, in URDF (= joint-array) order.
WRIST_JOINTS = ("wrist_x", "wrist_y", "wrist_z", "wrist_roll", "wrist_pitch", "wrist_yaw")
#: Limits of the prismatic wrist joints (m) and of the revolute ones (rad).
WRIST_LINEAR_LIMIT = 1.0
WRIST_ANGULAR_LIMIT = 2.0 * math.pi
#: Mass (kg) and isotropic inertia (kg·m², radius of gyration 1 cm) given to virtual links.
VIRTUAL_LINK_MASS = 1e-4
VIRTUAL_LINK_INERTIA = 1e-8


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
def _rot(axis: int, angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    m = np.eye(3)
    m[i, i], m[i, j], m[j, i], m[j, j] = c, -s, s, c
    return m


def wrist_pose_from_q(q_wrist) -> Pose:
    """Palm pose in the mount frame from the 6 wrist joint values (eq. 1 of the module doc)."""
    x, y, z, roll, pitch, yaw = np.asarray(q_wrist, dtype=float).reshape(6)
    r = _rot(0, roll) @ _rot(1, pitch) @ _rot(2, yaw)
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


# ------------------------------------------------------------------------ URDF derivation
def _fmt(values) -> str:
    return " ".join(repr(float(v)) for v in values)


def _rpy_to_matrix(rpy) -> np.ndarray:
    """URDF convention: ``R = Rz(yaw) Ry(pitch) Rx(roll)``."""
    r, p, y = rpy
    return _rot(2, y) @ _rot(1, p) @ _rot(0, r)


def _matrix_to_rpy(m: np.ndarray) -> np.ndarray:
    """Inverse of :func:`_rpy_to_matrix` (roll = 0 at the pitch = ±π/2 singularity)."""
    pitch = math.asin(max(-1.0, min(1.0, -m[2, 0])))
    if math.hypot(m[2, 1], m[2, 2]) > 1e-9:
        return np.array([math.atan2(m[2, 1], m[2, 2]), pitch, math.atan2(m[1, 0], m[0, 0])])
    return np.array([0.0, pitch, math.atan2(-m[0, 1], m[1, 1])])


def _origin(elem: ET.Element) -> tuple[np.ndarray, np.ndarray]:
    o = elem.find("origin")
    xyz = (o.get("xyz") if o is not None else None) or "0 0 0"
    rpy = (o.get("rpy") if o is not None else None) or "0 0 0"
    return np.array([float(v) for v in xyz.split()]), np.array([float(v) for v in rpy.split()])


def _set_origin(elem: ET.Element, xyz, rpy) -> None:
    o = elem.find("origin")
    if o is None:
        o = ET.SubElement(elem, "origin")
    o.set("xyz", _fmt(xyz))
    o.set("rpy", _fmt(rpy))


def _add_inertial(link: ET.Element, mass: float, diag, xyz=(0.0, 0.0, 0.0)) -> None:
    inertial = ET.SubElement(link, "inertial")
    ET.SubElement(inertial, "origin", xyz=_fmt(xyz), rpy="0 0 0")
    ET.SubElement(inertial, "mass", value=repr(float(mass)))
    ET.SubElement(inertial, "inertia", ixx=repr(float(diag[0])), ixy="0", ixz="0",
                  iyy=repr(float(diag[1])), iyz="0", izz=repr(float(diag[2])))


def _inertia_tensor(inertial: ET.Element) -> np.ndarray:
    a = inertial.find("inertia").attrib
    g = lambda k: float(a.get(k, "0"))  # noqa: E731
    t = np.array([[g("ixx"), g("ixy"), g("ixz")], [g("ixy"), g("iyy"), g("iyz")],
                  [g("ixz"), g("iyz"), g("izz")]])
    _, rpy = _origin(inertial)
    r = _rpy_to_matrix(rpy)
    return r @ t @ r.T  # in the link frame's axes


def _collision_points(link: ET.Element) -> np.ndarray:
    """(k, 3) points in the link frame whose convex hull is the link's collision geometry
    (box corners, mesh vertices; spheres/cylinders by their bounding boxes)."""
    import trimesh

    pts = []
    for col in link.findall("collision"):
        xyz, rpy = _origin(col)
        geom = col.find("geometry")
        box, mesh = geom.find("box"), geom.find("mesh")
        sphere, cyl = geom.find("sphere"), geom.find("cylinder")
        if box is not None:
            h = np.array([float(v) for v in box.get("size").split()]) / 2
            local = h * np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
        elif mesh is not None:
            scale = np.array([float(v) for v in (mesh.get("scale") or "1 1 1").split()])
            local = np.asarray(trimesh.load(mesh.get("filename"), force="mesh", process=False).vertices) * scale
        elif sphere is not None or cyl is not None:
            r = float((sphere if sphere is not None else cyl).get("radius"))
            hz = r if sphere is not None else float(cyl.get("length")) / 2
            local = np.array([[sx * r, sy * r, sz * hz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
        else:
            raise ValueError(f"link {link.get('name')!r}: unsupported collision geometry")
        pts.append(local @ _rpy_to_matrix(rpy).T + xyz)
    return np.concatenate(pts) if pts else np.zeros((0, 3))


def _realizable(mass: float, inertia: np.ndarray, com: np.ndarray, points: np.ndarray) -> bool:
    """Whether some rigid body of ``mass`` inside the convex hull of ``points`` (link frame),
    with centre of mass ``com``, can have ``inertia`` (about the COM, link axes).

    Necessary conditions: principal moments ``I_i > 0`` with the triangle inequality
    ``I_i + I_j >= I_k`` (``I_i = ∫ (|r|² - r_i²) dm``), and ``I_k <= m max|r - com|²`` (no mass
    outside the geometry). Links without collision geometry are checked on the first only.
    """
    eig = np.linalg.eigvalsh(0.5 * (inertia + inertia.T))
    if eig[0] <= 0 or eig[0] + eig[1] < eig[2] * (1 - 1e-9):
        return False
    if len(points) == 0:
        return True
    r_max = float(np.max(np.linalg.norm(points - com, axis=1)))
    return eig[2] <= mass * r_max**2 * (1 + 1e-9)


def _fix_inertials(robot: ET.Element) -> tuple[list[str], list[str]]:
    """Give inertia-less links the virtual mass; replace unrealizable tensors by the solid box
    of the collision bounding box (mass and COM kept). Returns ``(virtual, replaced)`` names."""
    virtual, replaced = [], []
    for link in robot.findall("link"):
        inertial = link.find("inertial")
        if inertial is None:
            if link.find("collision") is not None:
                raise RuntimeError(f"link {link.get('name')!r} has collision shapes but no "
                                   "<inertial>; give it a real mass in the builder")
            _add_inertial(link, VIRTUAL_LINK_MASS, [VIRTUAL_LINK_INERTIA] * 3)
            virtual.append(link.get("name"))
            continue
        mass = float(inertial.find("mass").get("value"))
        if not mass > 0:
            raise RuntimeError(f"link {link.get('name')!r} has mass {mass}; engines need > 0")
        com, _ = _origin(inertial)
        points = _collision_points(link)
        if _realizable(mass, _inertia_tensor(inertial), com, points):
            continue
        if len(points) == 0:
            raise RuntimeError(f"link {link.get('name')!r}: invalid inertia and no collision "
                               "geometry to derive one from")
        ext = points.max(axis=0) - points.min(axis=0)
        diag = mass / 12.0 * np.array([ext[1]**2 + ext[2]**2, ext[0]**2 + ext[2]**2,
                                       ext[0]**2 + ext[1]**2])
        link.remove(inertial)
        _add_inertial(link, mass, diag, com)
        replaced.append(link.get("name"))
    return virtual, replaced


def _reroot(robot: ET.Element, new_root: str) -> list[str]:
    """Make ``new_root`` the root of the URDF tree by reversing the (fixed) joints on the path
    from the current root: parent and child swapped, origin inverted. Returns their names."""
    parent_joint = {j.find("child").get("link"): j for j in robot.findall("joint")}
    reversed_names = []
    link = new_root
    path = []
    while link in parent_joint:
        joint = parent_joint[link]
        path.append(joint)
        link = joint.find("parent").get("link")
    for joint in path:
        if joint.get("type") != "fixed":
            raise RuntimeError(f"cannot re-root at {new_root!r}: joint {joint.get('name')!r} on "
                               "the path from the source root is not fixed")
        parent, child = joint.find("parent"), joint.find("child")
        p_name, c_name = parent.get("link"), child.get("link")
        parent.set("link", c_name)
        child.set("link", p_name)
        xyz, rpy = _origin(joint)
        r_inv = _rpy_to_matrix(rpy).T
        _set_origin(joint, -r_inv @ xyz, _matrix_to_rpy(r_inv))
        reversed_names.append(joint.get("name"))
    return reversed_names


def _source_mimic(robot: ET.Element) -> dict[str, tuple[str, float, float]]:
    """The source's mimic tags, chains resolved to a non-mimic leader."""
    tags = {}
    for j in robot.findall("joint"):
        m = j.find("mimic")
        if m is not None:
            tags[j.get("name")] = (m.get("joint"), float(m.get("multiplier", "1")),
                                   float(m.get("offset", "0")))
    resolved = {}
    for follower, (leader, mult, off) in tags.items():
        seen = {follower}
        while leader in tags:
            if leader in seen:
                raise RuntimeError(f"cyclic <mimic> chain through {leader!r}")
            seen.add(leader)
            up, m2, o2 = tags[leader]
            leader, mult, off = up, mult * m2, mult * o2 + off  # q_f = m (m2 q + o2) + o
        resolved[follower] = (leader, mult, off)
    return resolved


def _check_source(spec: HandSpec, robot: ET.Element, source: Path) -> None:
    """Fail loudly if the source URDF no longer matches the spec (e.g. a new mani-skill)."""
    hint = f"{source} does not match HandSpec {spec.name!r}: "
    links = {link.get("name") for link in robot.findall("link")}
    for name in (spec.palm_link, *spec.fingertip_links):
        if name not in links:
            raise RuntimeError(hint + f"no link {name!r}; update resbench.tasks.robots.hands")
    movable = [j.get("name") for j in robot.findall("joint")
               if j.get("type") not in ("fixed", "floating")]
    fingers = [j for j in movable if j not in spec.frozen_joints]
    if fingers != list(spec.all_finger_joints) or not set(spec.frozen_joints) <= set(movable):
        raise RuntimeError(hint + f"movable joints {movable}, expected {list(spec.all_finger_joints)} "
                           f"plus frozen {list(spec.frozen_joints)}")
    mimic = _source_mimic(robot)
    want = {f: (lead, m, o) for f, lead, m, o in spec.mimic}
    if set(mimic) != set(want) or any(
            mimic[f][0] != want[f][0] or not np.allclose(mimic[f][1:], want[f][1:], atol=1e-9)
            for f in want):
        raise RuntimeError(hint + f"resolved <mimic> tags {mimic}, spec has {want}")


def _wrist_chain(robot: ET.Element, palm: str, names: tuple[str, ...]) -> None:
    """Insert ``world_mount`` and the 6 wrist joints ``names`` (x, y, z, roll, pitch, yaw) with
    their virtual links at the top of ``robot``; the last one's child is ``palm``."""
    elems = []
    mount = ET.Element("link", name=WORLD_MOUNT_LINK)
    _add_inertial(mount, VIRTUAL_LINK_MASS, [VIRTUAL_LINK_INERTIA] * 3)
    elems.append(mount)
    parent = WORLD_MOUNT_LINK
    axes = ["1 0 0", "0 1 0", "0 0 1"] * 2
    for i, name in enumerate(names):
        child = palm if i == 5 else f"{name}_link"
        if i < 5:
            link = ET.Element("link", name=child)
            _add_inertial(link, VIRTUAL_LINK_MASS, [VIRTUAL_LINK_INERTIA] * 3)
            elems.append(link)
        prismatic = i < 3
        joint = ET.Element("joint", name=name, type="prismatic" if prismatic else "revolute")
        ET.SubElement(joint, "origin", xyz="0 0 0", rpy="0 0 0")
        ET.SubElement(joint, "parent", link=parent)
        ET.SubElement(joint, "child", link=child)
        ET.SubElement(joint, "axis", xyz=axes[i])
        lim = WRIST_LINEAR_LIMIT if prismatic else WRIST_ANGULAR_LIMIT
        ET.SubElement(joint, "limit", lower=repr(-lim), upper=repr(lim), effort="1000",
                      velocity="100")
        elems.append(joint)
        parent = child
    for k, e in enumerate(elems):
        robot.insert(k, e)


def _resolved_meshes(source: Path, robot: ET.Element) -> dict[str, Path]:
    """Source mesh filename -> absolute path of a file both engines read (.glb -> cached .obj)."""
    out = {}
    for mesh in robot.iter("mesh"):
        name = mesh.get("filename")
        if name in out:
            continue
        if name.startswith("package://") or name.startswith("file://"):
            raise RuntimeError(f"{source}: mesh URI {name!r} is not a plain path")
        path = (source.parent / name).resolve()
        out[name] = path if path.suffix.lower() in PYBULLET_MESH_FORMATS else pybullet_readable_mesh(path)
    return out


def _derive_urdf(spec: HandSpec, source: Path, meshes: dict[str, Path]) -> str:
    tree = ET.parse(str(source))
    robot = tree.getroot()
    _check_source(spec, robot, source)
    robot.set("name", f"resbench_{spec.name}_floating")
    for mesh in robot.iter("mesh"):
        mesh.set("filename", str(meshes[mesh.get("filename")]))
    for joint in robot.findall("joint"):
        for tag in ("dynamics", "safety_controller"):
            for e in joint.findall(tag):
                joint.remove(e)
        if joint.get("name") in spec.frozen_joints:
            joint.set("type", "fixed")
            for tag in ("axis", "limit", "mimic"):
                for e in joint.findall(tag):
                    joint.remove(e)
    reversed_joints = _reroot(robot, spec.palm_link)
    virtual, replaced = _fix_inertials(robot)
    _wrist_chain(robot, spec.palm_link, spec.wrist_joints)
    ET.indent(tree, space="  ")
    header = (
        f"<!-- Derived by resbench.tasks.robots.hands.hand_urdf (builder {HAND_BUILDER_VERSION}) "
        f"from mani_skill/assets/robots/{spec.source_urdf}; do not edit.\n"
        f"     floating wrist: {', '.join(spec.wrist_joints)} ({WORLD_MOUNT_LINK} -> {spec.palm_link})\n"
        f"     welded at 0: {', '.join(spec.frozen_joints) or 'none'}\n"
        f"     reversed (re-rooted at the palm): {', '.join(reversed_joints) or 'none'}\n"
        f"     virtual mass {VIRTUAL_LINK_MASS} kg: {', '.join(virtual)}\n"
        f"     inertia replaced (unrealizable in the source): {', '.join(replaced) or 'none'} -->\n")
    return '<?xml version="1.0"?>\n' + header + ET.tostring(robot, encoding="unicode") + "\n"


def hand_urdf(spec: HandSpec) -> Path:
    """Path of the derived floating-wrist URDF of ``spec`` (module docstring), built on first
    use under ``<cache>/assets/hand-<name>-<hash>/<name>.urdf``.

    The hash covers the builder version, the mesh converter version, the spec fields the
    derivation reads, the source URDF's bytes and every referenced mesh's absolute path and
    bytes; gains do not enter it. Load with ``fixed_base=True``.
    """
    source = maniskill_robot_file(spec.source_urdf)
    meshes = _resolved_meshes(source, ET.parse(str(source)).getroot())
    digest: list[bytes | str] = [
        HAND_BUILDER_VERSION, CONVERTER_VERSION,
        repr((spec.name, spec.palm_link, spec.fingertip_links, spec.all_finger_joints,
              spec.frozen_joints, spec.mimic, spec.wrist_joints)),
        source.read_bytes()]
    for name in sorted(meshes):
        digest += [name, str(meshes[name]), meshes[name].read_bytes()]
    key = f"hand-{spec.name}-" + content_hash(*digest)

    def build(tmp: Path) -> None:
        text = _derive_urdf(spec, source, meshes)
        out = tmp / f"{spec.name}.urdf"
        out.write_text(text)
        # the file must describe exactly the joints the spec promises
        got = urdf_movable_joints(out)
        if got != hand_joint_names(spec):
            raise RuntimeError(f"derived {spec.name} URDF has movable joints {got}, expected "
                               f"{hand_joint_names(spec)}")

    return cached_dir(key, build) / f"{spec.name}.urdf"


def hand_mass(spec: HandSpec) -> float:
    """Moving mass of :func:`hand_urdf` ``(spec)``: every link but ``world_mount``, kg (the
    gravity load of ``wrist_z`` is this less the two virtual links before it, 0.2 g)."""
    root = ET.parse(str(hand_urdf(spec))).getroot()
    return float(sum(float(link.find("inertial/mass").get("value")) for link in root.findall("link")
                     if link.get("name") != WORLD_MOUNT_LINK))
