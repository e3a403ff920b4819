"""The derived Panda URDF: structure, cache, pinocchio agreement and torque control on both engines."""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from resbench.tasks.geometry import Pose, matrix_to_quat, quat_angle
from resbench.tasks.robots import assets
from resbench.tasks.robots.panda import (
    FINGER_TIP_Z,
    HELD_BLOCK_LINK,
    PANDA_ARM_JOINTS,
    PANDA_HOME_Q,
    HeldBlock,
    build_panda_urdf,
)
from resbench.tasks.sim import ENGINES, make_engine

pin = pytest.importorskip("pinocchio")

pytestmark = pytest.mark.usefixtures("_cache")  # every test of the module: a fresh asset cache

BLOCK = HeldBlock((0.015, 0.02, 0.05), mass=0.25, grasp_depth=0.012)


@pytest.fixture(scope="module")
def urdf(_cache):
    return build_panda_urdf(BLOCK)


@pytest.fixture(scope="module")
def model(urdf):
    return pin.buildModelFromUrdf(str(urdf))


def _frame(model, data, q, name) -> Pose:
    pin.framesForwardKinematics(model, data, q)
    m = data.oMf[model.getFrameId(name)]
    return Pose(np.array(m.translation), matrix_to_quat(np.array(m.rotation)))


# -------------------------------------------------------------------------------- structure
def test_urdf_structure(urdf):
    root = ET.parse(urdf).getroot()
    joints = {j.get("name"): j for j in root.findall("joint")}
    movable = [n for n, j in joints.items() if j.get("type") != "fixed"]
    assert movable == list(PANDA_ARM_JOINTS)
    assert joints["panda_finger_joint1"].get("type") == "fixed"
    assert root.find(".//dynamics") is None, "joint damping/friction must be removed"
    assert root.find(".//mimic") is None
    meshes = [m.get("filename") for m in root.iter("mesh")]
    assert meshes and not any(m.endswith(".glb") for m in meshes)
    for m in meshes:
        assert (urdf.parent / m).is_file(), m
    # every link has an inertial (PyBullet would give inertia-less links 1 kg)
    for link in root.findall("link"):
        assert link.find("inertial") is not None, link.get("name")
    # the closed fingers touch the block's sides
    left = joints["panda_finger_joint1"].find("origin").get("xyz").split()
    assert float(left[1]) == pytest.approx(BLOCK.half_size[1])


def test_cache_is_reused_and_keyed_by_the_block(urdf):
    assert str(urdf).startswith(str(assets.cache_root()))
    mtime = urdf.stat().st_mtime_ns
    assert build_panda_urdf(BLOCK) == urdf and urdf.stat().st_mtime_ns == mtime
    other = build_panda_urdf(HeldBlock((0.015, 0.02, 0.05), mass=0.3, grasp_depth=0.012))
    assert other != urdf and other.parent.parent == urdf.parent.parent
    empty = build_panda_urdf(None)
    assert HELD_BLOCK_LINK not in empty.read_text()
    leftovers = [p for p in assets.cache_root().iterdir() if p.name.startswith(".")]
    assert leftovers == [], "temporary build directories must be renamed or removed"


def test_converted_meshes_keep_their_frame():
    import trimesh

    glb = assets.maniskill_robot_file("panda/franka_description/meshes/visual/link3.glb")
    out = assets.pybullet_readable_mesh(glb)
    assert out.suffix == ".obj" and out.is_relative_to(assets.cache_root())
    a = trimesh.load(str(glb), force="mesh")
    b = trimesh.load(str(out), force="mesh")
    np.testing.assert_allclose(b.bounds, a.bounds, atol=1e-6)


def test_held_block_validation():
    with pytest.raises(ValueError, match="finger stroke"):
        HeldBlock((0.02, 0.05, 0.02), mass=0.1)
    with pytest.raises(ValueError, match="mass"):
        HeldBlock((0.02, 0.02, 0.02), mass=-0.1)
    with pytest.raises(ValueError, match="grasp_depth"):
        HeldBlock((0.02, 0.02, 0.02), mass=0.1, grasp_depth=0.03)
    b = HeldBlock((0.01, 0.02, 0.03), mass=1.2)
    # solid box: I_x = m/12 (ly^2 + lz^2) with l = 2 h
    np.testing.assert_allclose(b.inertia, 1.2 / 12 * np.array([0.04**2 + 0.06**2, 0.02**2 + 0.06**2,
                                                                0.02**2 + 0.04**2]))


# -------------------------------------------------------------------------------- pinocchio
def test_pinocchio_model(model):
    assert model.nq == 7 and model.nv == 7
    assert [model.names[i] for i in range(1, 8)] == list(PANDA_ARM_JOINTS)
    assert model.existFrame(HELD_BLOCK_LINK)
    # arm links (0.63 kg base excluded: it is the universe's) + hand + fingers + block
    moving = sum(model.inertias[i].mass for i in range(1, model.njoints))
    assert moving == pytest.approx(4.970684 + 0.646926 + 3.228604 + 3.587895 + 1.225946 + 1.666555
                                   + 0.735522 + 0.73 + 2 * 0.015 + BLOCK.mass, rel=1e-9)


def test_block_tip_frame_in_hand(model):
    data = model.createData()
    q = PANDA_HOME_Q
    hand = _frame(model, data, q, "panda_hand")
    tip = _frame(model, data, q, HELD_BLOCK_LINK)
    rel = hand.inv() * tip
    z_tip = FINGER_TIP_Z - BLOCK.grasp_depth + 2 * BLOCK.half_size[2]
    np.testing.assert_allclose(rel.p, [0, 0, z_tip], atol=1e-12)
    assert quat_angle(rel.q, [0.0, 1.0, 0.0, 0.0]) < 1e-9  # rpy = (pi, 0, 0)
    # the block's COM sits half a block height above the tip, towards the hand
    i = model.frames[model.getFrameId(HELD_BLOCK_LINK)].parentJoint
    assert i == 7


@pytest.mark.parametrize("engine_name", ENGINES)
def test_pinocchio_fk_matches_engine(engine_name, urdf, model):
    data = model.createData()
    engine = make_engine(engine_name)
    base = Pose(np.array([0.1, -0.2, 0.05]), np.array([math.cos(0.2), 0, 0, math.sin(0.2)]))
    engine.load_urdf("panda", urdf, base)
    rng = np.random.default_rng(7)
    lo, hi = model.lowerPositionLimit, model.upperPositionLimit
    for _ in range(3):
        q = rng.uniform(lo + 0.1, hi - 0.1)
        engine.set_joint_state("panda", q)
        for link in ("panda_link0", "panda_link4", "panda_hand", HELD_BLOCK_LINK):
            expected = base * _frame(model, data, q, link)
            got = engine.get_link_pose("panda", link)
            assert np.linalg.norm(got.p - expected.p) < 1e-4, link
            assert quat_angle(got.q, expected.q) < 1e-4, link
    engine.close()


# -------------------------------------------------------------------------- torque control
@pytest.mark.parametrize("engine_name", ENGINES)
def test_zero_torque_falls_and_gravity_torque_holds(engine_name, urdf, model):
    data = model.createData()
    engine = make_engine(engine_name)
    engine.load_urdf("panda", urdf, Pose(np.zeros(3), np.array([1.0, 0, 0, 0])))
    q0 = PANDA_HOME_Q + np.array([0.3, 0.4, -0.2, 0.3, 0.2, -0.3, 0.1])
    tip0 = _frame(model, data, q0, HELD_BLOCK_LINK).p

    engine.set_joint_state("panda", q0)
    engine.set_joint_torques("panda", np.zeros(7))
    engine.step(300)
    q, _ = engine.get_joint_state("panda")
    assert np.abs(q - q0).max() > 0.05, "with zero torque the arm must fall"

    engine.set_joint_state("panda", q0)
    for _ in range(500):  # 0.5 s
        q, _ = engine.get_joint_state("panda")
        engine.set_joint_torques("panda", pin.computeGeneralizedGravity(model, data, q))
        engine.step(1)
    q, qd = engine.get_joint_state("panda")
    drift = np.linalg.norm(engine.get_link_pose("panda", HELD_BLOCK_LINK).p - tip0)
    assert drift < 1e-3, f"gravity compensation drifted {drift * 1e3:.2f} mm: extra damping/bias?"
    assert np.abs(qd).max() < 1e-2
    engine.close()
