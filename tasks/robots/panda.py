"""The Franka Emika Panda: its URDF (one derived file loaded by every engine and by pinocchio) and
the robot object :class:`PandaRobot`.

:class:`PandaRobot` bundles the URDF, the 1 kHz Cartesian impedance controller
(``resbench.tasks.control.impedance``) with its gains and the Panda's torque limits, the
controller's model (``resbench.tasks.robots.model``) and the plant's joint friction
(``resbench.tasks.control.friction``). A task picks it by name
(``resbench.tasks.robots.make_robot("panda", ...)``) and talks to it in the world frame:
``build`` once, ``reset`` per episode, ``set_target`` at the policy rate, ``control`` at the
physics rate; block insertion only says which block the hand holds.

Source: ``mani_skill/assets/robots/panda/panda_v2.urdf`` from the installed wheel. The derived
URDF (:func:`build_panda_urdf`) differs from it as follows, and only as follows:

- the two finger joints are **fixed**, closed on the held block (or fully closed without one);
  the arm has exactly 7 movable joints ``panda_joint1..7``;
- every joint ``<dynamics>`` (damping, friction, ...) is removed: the plant's joint friction is
  added by the env, identically on every engine;
- the geometry-less frames ``panda_link8``, ``panda_hand_tcp`` and the finger-pad frames are
  removed (``panda_hand`` hangs off ``panda_link7`` with the same transform). PyBullet would give
  each inertia-less link 1 kg, which would make the engines disagree with pinocchio;
- visual ``.glb`` meshes are converted to ``.obj`` (PyBullet cannot read glTF);
- with a :class:`HeldBlock`, a link ``held_block`` is attached to ``panda_hand`` by a fixed joint.

``held_block`` frame: origin at the **centre of the block's bottom face** (the tip that goes
into a hole first), ``z`` pointing from the tip into the block (towards the hand), ``x`` along
the hand's ``x`` and ``y`` along the finger-closing axis (``-y`` of the hand). With the gripper
pointing straight down (hand orientation ``(0, 1, 0, 0)`` wxyz) the ``held_block`` frame is
world-aligned.
"""

from __future__ import annotations

import math
import shutil
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from resbench.tasks.control.friction import JointFriction, PlantJointFriction
from resbench.tasks.control.impedance import CartesianImpedanceController, ImpedanceGains
from resbench.tasks.geometry import Pose
from resbench.tasks.robots.assets import (
    CONVERTER_VERSION,
    cached_dir,
    content_hash,
    convert_mesh_to_obj,
    maniskill_robot_file,
)
from resbench.tasks.robots.model import RobotModel
from resbench.tasks.sim.base import Engine

#: Source URDF inside the mani_skill wheel (relative to ``mani_skill/assets/robots``).
PANDA_SOURCE_URDF = "panda/panda_v2.urdf"
#: Bump when the URDF derivation changes.
PANDA_BUILDER_VERSION = "2"

#: Movable joints of the derived URDF, in order.
PANDA_ARM_JOINTS = tuple(f"panda_joint{i}" for i in range(1, 8))
#: Base, hand and held-block link names.
PANDA_BASE_LINK = "panda_link0"
PANDA_HAND_LINK = "panda_hand"
HELD_BLOCK_LINK = "held_block"
#: A comfortable joint configuration with the gripper pointing down, rad.
PANDA_HOME_Q = np.array([0.0, -0.3, 0.0, -2.2, 0.0, 2.0, math.pi / 4])
#: The Panda's usual 'ready' posture, the start of the reset IK, rad.
PANDA_READY = np.array([0.0, -np.pi / 4, 0.0, -3 * np.pi / 4, 0.0, np.pi / 2, np.pi / 4])
#: Joint torque limits (N·m), from the robot's datasheet; the controller clips to them.
PANDA_TORQUE_LIMITS = (87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0)

# Finger geometry of panda_v2.urdf (metres, hand frame): the finger joints sit at z = 0.0584;
# the rubber pad is a box of height 18.5 mm centred 45.25 mm up the finger, so the distal end of
# the pads is at z = 0.0584 + 0.04525 + 0.00925 and its inner face at y = ±q (joint position q).
FINGER_JOINT_Z = 0.0584
FINGER_PAD_LENGTH = 0.0185
FINGER_TIP_Z = FINGER_JOINT_Z + 0.04525 + FINGER_PAD_LENGTH / 2
FINGER_MAX_OPENING = 0.04  # joint upper limit, per finger


@dataclass(frozen=True)
class HeldBlock:
    """A solid box held between the closed fingers of the Panda."""

    half_size: tuple[float, float, float]
    """Half extents (3,) along the ``held_block`` frame axes, m. ``half_size[1]`` is the half
    width between the fingers (<= 0.04 m, the finger stroke)."""
    mass: float
    """Mass, kg (>= 0; 0 for a controller model that ignores the load). The inertia is the
    solid box's."""
    grasp_depth: float = 0.01
    """How far the block sits inside the fingers, m: the length of block, measured from its top
    face (the face towards the palm) down to the distal end of the finger pads, that is held
    between the pads. In (0, 18.5 mm] (the pad length) and at most the block height."""

    def __post_init__(self) -> None:
        h = tuple(float(x) for x in self.half_size)
        if len(h) != 3 or min(h) <= 0:
            raise ValueError(f"HeldBlock.half_size must be 3 positive numbers (m), got {self.half_size}")
        object.__setattr__(self, "half_size", h)
        if h[1] > FINGER_MAX_OPENING:
            raise ValueError(f"HeldBlock.half_size[1] = {h[1]} m exceeds the finger stroke "
                             f"({FINGER_MAX_OPENING} m per finger); the gripper cannot hold it")
        if not self.mass >= 0:
            raise ValueError(f"HeldBlock.mass must be >= 0 kg (0: a massless block, as in a "
                             f"controller model that ignores the load), got {self.mass}")
        if not 0 < self.grasp_depth <= min(FINGER_PAD_LENGTH, 2 * h[2]):
            raise ValueError(
                f"HeldBlock.grasp_depth must be in (0, {min(FINGER_PAD_LENGTH, 2 * h[2]):.4g}] m "
                f"(pad length {FINGER_PAD_LENGTH} m, block height {2 * h[2]} m), got {self.grasp_depth}")

    @property
    def inertia(self) -> np.ndarray:
        """Principal inertia (3,) about the block centre, kg·m² (solid box)."""
        lx, ly, lz = 2.0 * np.asarray(self.half_size)
        return self.mass / 12.0 * np.array([ly**2 + lz**2, lx**2 + lz**2, lx**2 + ly**2])

    @property
    def finger_opening(self) -> float:
        """Finger joint position when closed on the block, m (= half width)."""
        return self.half_size[1]

    @property
    def tip_in_hand(self) -> tuple[np.ndarray, tuple[float, float, float]]:
        """Origin ``xyz`` (3,) m and ``rpy`` rad of the ``held_block`` frame in ``panda_hand``.

        The top face is at hand ``z = FINGER_TIP_Z - grasp_depth``; the tip (bottom face) one
        block height further along +z; ``rpy = (pi, 0, 0)`` turns +z back towards the hand.
        """
        z_tip = FINGER_TIP_Z - self.grasp_depth + 2.0 * self.half_size[2]
        return np.array([0.0, 0.0, z_tip]), (math.pi, 0.0, 0.0)


def _fmt(values) -> str:
    return " ".join(repr(float(v)) for v in values)


def _mesh_bundle(source: Path) -> tuple[Path, dict[str, str]]:
    """Cache dir with the Panda meshes PyBullet/SAPIEN/pinocchio can all read, and a map from
    the source URDF's mesh filenames to paths relative to that dir."""
    root = ET.parse(str(source)).getroot()
    names = sorted({m.get("filename") for m in root.iter("mesh")})
    mapping = {n: (str(Path(n).with_suffix(".obj")) if Path(n).suffix.lower() == ".glb" else n)
               for n in names}
    digest = [CONVERTER_VERSION, source.read_bytes()]
    for n in names:
        digest += [n, (source.parent / n).read_bytes()]
    key = "panda-meshes-" + content_hash(*digest)

    def build(tmp: Path) -> None:
        for src_name, dst_name in mapping.items():
            src, dst = source.parent / src_name, tmp / dst_name
            dst.parent.mkdir(parents=True, exist_ok=True)
            if src_name == dst_name:
                shutil.copyfile(src, dst)
            else:
                convert_mesh_to_obj(src, dst)

    return cached_dir(key, build), mapping


def _origin(elem: ET.Element) -> tuple[np.ndarray, np.ndarray]:
    o = elem.find("origin")
    xyz = np.array([float(x) for x in (o.get("xyz", "0 0 0") if o is not None else "0 0 0").split()])
    rpy = np.array([float(x) for x in (o.get("rpy", "0 0 0") if o is not None else "0 0 0").split()])
    return xyz, rpy


def _set_origin(elem: ET.Element, xyz, rpy) -> None:
    o = elem.find("origin")
    if o is None:
        o = ET.SubElement(elem, "origin")
    o.set("xyz", _fmt(xyz))
    o.set("rpy", _fmt(rpy))


def _derive_urdf(source: Path, mesh_prefix: str, mesh_map: dict[str, str],
                 held_block: HeldBlock | None) -> str:
    tree = ET.parse(str(source))
    robot = tree.getroot()
    links = {l.get("name"): l for l in robot.findall("link")}
    joints = {j.get("name"): j for j in robot.findall("joint")}

    # meshes -> converted bundle
    for mesh in robot.iter("mesh"):
        mesh.set("filename", f"{mesh_prefix}/{mesh_map[mesh.get('filename')]}")

    # no engine-side joint dynamics; drop the controller hints that no engine uses
    for joint in joints.values():
        for tag in ("dynamics", "safety_controller"):
            for e in joint.findall(tag):
                joint.remove(e)

    # remove geometry-less frames; panda_hand hangs off panda_link7 with link8's transform
    # (panda_joint8 has rpy = 0, so the composition is a plain sum of the two origins)
    j8, jh = joints["panda_joint8"], joints["panda_hand_joint"]
    xyz8, rpy8 = _origin(j8)
    xyzh, rpyh = _origin(jh)
    if np.any(rpy8 != 0):
        raise RuntimeError("panda_v2.urdf changed: panda_joint8 has a rotation; update _derive_urdf")
    jh.find("parent").set("link", "panda_link7")
    _set_origin(jh, xyz8 + xyzh, rpyh)
    for name in ("panda_joint8", "panda_hand_tcp_joint", "panda_leftfinger_pad_joint",
                 "panda_rightfinger_pad_joint"):
        robot.remove(joints.pop(name))
    for name in ("panda_link8", "panda_hand_tcp", "panda_leftfinger_pad", "panda_rightfinger_pad"):
        robot.remove(links.pop(name))

    # fingers: fixed, closed on the block
    opening = held_block.finger_opening if held_block is not None else 0.0
    for name in ("panda_finger_joint1", "panda_finger_joint2"):
        joint = joints[name]
        axis = np.array([float(x) for x in joint.find("axis").get("xyz").split()])
        xyz, rpy = _origin(joint)
        _set_origin(joint, xyz + opening * axis, rpy)
        joint.set("type", "fixed")
        for tag in ("axis", "limit", "mimic"):
            for e in joint.findall(tag):
                joint.remove(e)

    if held_block is not None:
        h = np.asarray(held_block.half_size)
        size = _fmt(2.0 * h)
        inertia = held_block.inertia
        link = ET.SubElement(robot, "link", name=HELD_BLOCK_LINK)
        for tag in ("visual", "collision"):
            geom_parent = ET.SubElement(link, tag)
            ET.SubElement(geom_parent, "origin", xyz=_fmt([0, 0, h[2]]), rpy="0 0 0")
            ET.SubElement(ET.SubElement(geom_parent, "geometry"), "box", size=size)
            if tag == "visual":
                mat = ET.SubElement(geom_parent, "material", name="held_block_color")
                ET.SubElement(mat, "color", rgba="0.85 0.45 0.15 1")
        inertial = ET.SubElement(link, "inertial")
        ET.SubElement(inertial, "origin", xyz=_fmt([0, 0, h[2]]), rpy="0 0 0")
        ET.SubElement(inertial, "mass", value=repr(float(held_block.mass)))
        ET.SubElement(inertial, "inertia", ixx=repr(float(inertia[0])), ixy="0", ixz="0",
                      iyy=repr(float(inertia[1])), iyz="0", izz=repr(float(inertia[2])))
        xyz, rpy = held_block.tip_in_hand
        joint = ET.SubElement(robot, "joint", name="held_block_joint", type="fixed")
        ET.SubElement(joint, "parent", link=PANDA_HAND_LINK)
        ET.SubElement(joint, "child", link=HELD_BLOCK_LINK)
        ET.SubElement(joint, "origin", xyz=_fmt(xyz), rpy=_fmt(rpy))

    ET.indent(tree, space="  ")
    header = ("<!-- Derived by resbench.tasks.robots.panda.build_panda_urdf from "
              f"mani_skill/assets/robots/{PANDA_SOURCE_URDF}; do not edit. -->\n")
    return '<?xml version="1.0"?>\n' + header + ET.tostring(robot, encoding="unicode") + "\n"


def build_panda_urdf(held_block: HeldBlock | None = None) -> Path:
    """Path of the derived 7-DoF Panda URDF (see the module docstring), built on first use.

    Args:
        held_block: the block held between the fingers, or None for an empty, closed gripper.

    Returns:
        ``<cache>/assets/panda-<hash>/panda.urdf``; meshes are referenced relative to it.
    """
    source = maniskill_robot_file(PANDA_SOURCE_URDF)
    bundle, mesh_map = _mesh_bundle(source)
    block_key = "none" if held_block is None else repr(
        (held_block.half_size, float(held_block.mass), float(held_block.grasp_depth)))
    key = "panda-" + content_hash(PANDA_BUILDER_VERSION, bundle.name, source.read_bytes(), block_key)
    text = _derive_urdf(source, f"../{bundle.name}", mesh_map, held_block)

    def build(tmp: Path) -> None:
        (tmp / "panda.urdf").write_text(text)

    return cached_dir(key, build) / "panda.urdf"


# ------------------------------------------------------------------------------ the robot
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
        self.controller = CartesianImpedanceController(self.model, self.gains,
                                                       torque_limits=PANDA_TORQUE_LIMITS)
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
