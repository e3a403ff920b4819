"""The derived floating-wrist hand URDFs: structure, cache, and the same kinematics on both engines
(and as the mani-skill source)."""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from resbench.tasks.geometry import Pose, matrix_to_quat, quat_angle
from resbench.tasks.robots import assets
from resbench.tasks.robots.hand_specs import (
    HANDS,
    WRIST_JOINTS,
    HandSpec,
    UnknownHandError,
    hand_joint_names,
    hand_spec,
    wrist_pose_from_q,
    wrist_q_from_pose,
)
from resbench.tasks.robots.hand_urdf import WORLD_MOUNT_LINK, hand_mass, hand_urdf
from resbench.tasks.sim import ENGINES, make_engine
from resbench.tasks.sim.base import urdf_movable_joints

pytestmark = pytest.mark.usefixtures("_cache")  # every test of the module: a fresh asset cache

#: Moving mass of each derived hand, kg (the source files' link masses + < 1 g of virtual links):
#: Allegro v4 0.974 kg (Wonik's datasheet: ≈ 1.1 kg with cabling), Inspire RH56DFX 0.345 kg.
EXPECTED_MASS = {"allegro": (0.9, 1.2), "inspire": (0.3, 0.6)}


@pytest.fixture(scope="module")
def engines(_cache):
    """``get(hand, backend)`` -> an engine with the hand loaded as ``"hand"`` (one per pair)."""
    made = {}

    def get(hand: str, backend: str):
        if (hand, backend) not in made:
            e = make_engine(backend, dt=1 / 240)
            e.load_urdf("hand", hand_urdf(hand_spec(hand)), Pose.identity(), fixed_base=True)
            made[hand, backend] = e
        return made[hand, backend]

    yield get
    for e in made.values():
        e.close()


def _limits(spec: HandSpec) -> np.ndarray:
    """(n, 2) joint limits of the derived URDF in :func:`hand_joint_names` order."""
    root = ET.parse(hand_urdf(spec)).getroot()
    lim = {j.get("name"): (float(j.find("limit").get("lower")), float(j.find("limit").get("upper")))
           for j in root.findall("joint") if j.get("type") in ("revolute", "prismatic")}
    return np.array([lim[j] for j in hand_joint_names(spec)])


def _random_q(spec: HandSpec, rng: np.random.Generator) -> np.ndarray:
    lim = _limits(spec)
    return rng.uniform(lim[:, 0], lim[:, 1])


# --------------------------------------------------------------------------------- lookup
def test_unknown_hand_names_the_valid_ones():
    with pytest.raises(UnknownHandError) as info:
        hand_spec("alegro")
    msg = str(info.value)
    assert "'alegro'" in msg and "Did you mean 'allegro'" in msg
    assert all(name in msg for name in HANDS)


@pytest.mark.parametrize("hand", list(HANDS))
def test_spec_is_consistent(hand):
    spec = hand_spec(hand)
    assert spec.name == hand
    assert spec.wrist_joints == WRIST_JOINTS
    n = len(hand_joint_names(spec))
    assert n == 6 + len(spec.all_finger_joints)
    kp, kd, fl = spec.drive_gains()
    assert kp.shape == kd.shape == fl.shape == (n,)
    assert np.all(kp > 0) and np.all(kd > 0) and np.all(fl > 0)
    # the rest pose is inside the joint limits
    lim = _limits(spec)
    assert np.all(lim[:, 0] <= spec.rest_q) and np.all(spec.rest_q <= lim[:, 1])
    with pytest.raises(ValueError, match="rest_finger_q"):
        HandSpec(**{**spec.__dict__, "rest_finger_q": (0.0,)})


def test_inspire_mimic_composes_the_source_tags():
    """HandSpec.mimic (followers as functions of actuated joints) = the source's chained tags
    applied one after the other (thumb IP -> MCP -> CMC pitch)."""
    spec = hand_spec("inspire")
    src = ET.parse(assets.maniskill_robot_file(spec.source_urdf)).getroot()
    tags = {j.get("name"): (j.find("mimic").get("joint"), float(j.find("mimic").get("multiplier")),
                            float(j.find("mimic").get("offset")))
            for j in src.findall("joint") if j.find("mimic") is not None}
    assert tags[spec.all_finger_joints[3]][0] == spec.all_finger_joints[2]  # IP mimics MCP
    q_act = np.array([-0.7, -0.3, -1.0, -0.5, -0.2, -1.3])
    full = dict(zip(spec.all_finger_joints, spec.full_finger_q(q_act)))
    for follower, (leader, mult, off) in tags.items():
        assert full[follower] == pytest.approx(mult * full[leader] + off, abs=1e-12), follower
    assert spec.full_finger_q(np.tile(q_act, (2, 1))).shape == (2, 12)
    assert hand_spec("allegro").mimic == ()


# ------------------------------------------------------------------------------ structure
@pytest.mark.parametrize("hand", list(HANDS))
def test_urdf_structure(hand):
    spec = hand_spec(hand)
    path = hand_urdf(spec)
    root = ET.parse(path).getroot()
    assert urdf_movable_joints(path) == hand_joint_names(spec)  # also: no zero-mass collider
    links = {l.get("name"): l for l in root.findall("link")}
    joints = {j.get("name"): j for j in root.findall("joint")}
    children = {j.find("child").get("link") for j in joints.values()}
    assert [l for l in links if l not in children] == [WORLD_MOUNT_LINK]
    assert links[WORLD_MOUNT_LINK].find("collision") is None
    # the wrist chain: world_mount -> x -> y -> z -> roll -> pitch -> yaw -> palm
    parent = WORLD_MOUNT_LINK
    for i, name in enumerate(WRIST_JOINTS):
        j = joints[name]
        assert j.get("type") == ("prismatic" if i < 3 else "revolute")
        assert j.find("parent").get("link") == parent
        assert np.array_equal([float(v) for v in j.find("axis").get("xyz").split()], np.eye(3)[i % 3])
        parent = j.find("child").get("link")
    assert parent == spec.palm_link
    # every link has a positive mass and a physically valid inertia (PyBullet zeroes others)
    for name, link in links.items():
        mass = float(link.find("inertial/mass").get("value"))
        assert mass > 0, name
        a = link.find("inertial/inertia").attrib
        g = lambda k: float(a.get(k, "0"))  # noqa: E731
        eig = np.linalg.eigvalsh([[g("ixx"), g("ixy"), g("ixz")], [g("ixy"), g("iyy"), g("iyz")],
                                  [g("ixz"), g("iyz"), g("izz")]])
        assert eig[0] > 0 and eig[0] + eig[1] >= eig[2] * (1 - 1e-9), (name, eig)
    meshes = [m.get("filename") for m in root.iter("mesh")]
    assert meshes and all(m.startswith("/") and not m.endswith(".glb") for m in meshes)
    assert all((path.parent / m).is_file() for m in meshes)
    assert root.find(".//dynamics") is None
    mimic = {j.get("name") for j in joints.values() if j.find("mimic") is not None}
    assert mimic == {f for f, _, _, _ in spec.mimic}, "source <mimic> tags are kept"


@pytest.mark.parametrize("hand", list(HANDS))
def test_mass_is_plausible(hand):
    lo, hi = EXPECTED_MASS[hand]
    assert lo < hand_mass(hand_spec(hand)) < hi


@pytest.mark.parametrize("hand", list(HANDS))
def test_cache_is_reused(hand, monkeypatch):
    spec = hand_spec(hand)
    first = hand_urdf(spec)
    mtime = first.stat().st_mtime_ns

    def no_rebuild(*a, **k):
        raise AssertionError("the derived URDF was rebuilt although it is cached")

    monkeypatch.setattr("resbench.tasks.robots.hand_urdf._derive_urdf", no_rebuild)
    assert hand_urdf(hand_spec(hand)) == first
    assert first.stat().st_mtime_ns == mtime
    assert first.parent.parent == assets.cache_root()


# --------------------------------------------------------------------------------- engines
@pytest.mark.parametrize("backend", ENGINES)
@pytest.mark.parametrize("hand", list(HANDS))
def test_loads_with_the_promised_joints_and_links(hand, backend, engines):
    spec = hand_spec(hand)
    e = engines(hand, backend)
    assert e.joint_names("hand") == hand_joint_names(spec)
    assert {spec.palm_link, *spec.fingertip_links} <= set(e.link_names("hand"))


@pytest.mark.parametrize("backend", ENGINES)
@pytest.mark.parametrize("hand", list(HANDS))
def test_wrist_joints_are_the_palm_pose(hand, backend, engines):
    spec = hand_spec(hand)
    e = engines(hand, backend)
    q = spec.rest_q.copy()
    e.set_joint_state("hand", q)
    p0 = e.get_link_pose("hand", spec.palm_link)
    np.testing.assert_allclose(p0.p, 0.0, atol=1e-6)
    q[0] = 0.1  # wrist_x
    e.set_joint_state("hand", q)
    p1 = e.get_link_pose("hand", spec.palm_link)
    np.testing.assert_allclose(p1.p - p0.p, [0.1, 0.0, 0.0], atol=1e-6)
    assert quat_angle(p1.q, p0.q) < 1e-5
    # any wrist configuration: the palm pose is eq. (1), and eq. (1) inverts
    rng = np.random.default_rng(7)
    for _ in range(3):
        q = _random_q(spec, rng)
        e.set_joint_state("hand", q)
        palm = e.get_link_pose("hand", spec.palm_link)
        want = wrist_pose_from_q(q[:6])
        np.testing.assert_allclose(palm.p, want.p, atol=1e-5)
        assert quat_angle(palm.q, want.q) < 1e-5
        np.testing.assert_allclose(wrist_q_from_pose(palm, q_ref=q[:6]), q[:6], atol=1e-4)


@pytest.mark.parametrize("hand", list(HANDS))
def test_same_kinematics_on_both_engines(hand, engines):
    spec = hand_spec(hand)
    pb, sp = engines(hand, "pybullet"), engines(hand, "sapien")
    rng = np.random.default_rng(0)
    for _ in range(3):
        q = _random_q(spec, rng)
        pb.set_joint_state("hand", q)
        sp.set_joint_state("hand", q)
        for link in (spec.palm_link, *spec.fingertip_links):
            a, b = pb.get_link_pose("hand", link), sp.get_link_pose("hand", link)
            np.testing.assert_allclose(a.p, b.p, atol=1e-4, err_msg=link)
            assert quat_angle(a.q, b.q) < 1e-4, link
        np.testing.assert_allclose(sp.get_joint_state("hand")[0], q, atol=1e-5)


@pytest.mark.parametrize("hand", list(HANDS))
def test_finger_kinematics_match_the_source_urdf(hand, engines):
    """Every source link in the palm frame, derived URDF on PyBullet vs the untouched mani-skill
    URDF in pinocchio: re-rooting (inverted joint origins) and welding kept the kinematics."""
    pin = pytest.importorskip("pinocchio")
    spec = hand_spec(hand)
    model = pin.buildModelFromUrdf(str(assets.maniskill_robot_file(spec.source_urdf)))
    data = model.createData()
    source_links = [l.get("name") for l in ET.parse(
        assets.maniskill_robot_file(spec.source_urdf)).getroot().findall("link")]
    assert {spec.palm_link, *spec.fingertip_links} <= set(source_links)
    e = engines(hand, "pybullet")
    rng = np.random.default_rng(1)
    for _ in range(3):
        q = _random_q(spec, rng)
        e.set_joint_state("hand", q)
        qs = pin.neutral(model)
        for name, value in zip(hand_joint_names(spec)[6:], q[6:]):
            qs[model.joints[model.getJointId(name)].idx_q] = value  # frozen joints stay at 0
        pin.framesForwardKinematics(model, data, qs)
        o_palm = data.oMf[model.getFrameId(spec.palm_link)]
        palm = e.get_link_pose("hand", spec.palm_link)
        for link in source_links:
            want = o_palm.actInv(data.oMf[model.getFrameId(link)])
            got = palm.inv() * e.get_link_pose("hand", link)
            np.testing.assert_allclose(got.p, want.translation, atol=1e-6, err_msg=link)
            assert quat_angle(got.q, matrix_to_quat(want.rotation)) < 1e-6, link


# ------------------------------------------------------------------------ wrist conversions
def test_wrist_q_from_pose_unwraps_and_handles_gimbal_lock():
    q = np.array([0.1, -0.2, 0.3, 0.4, -0.5, 0.6])
    pose = wrist_pose_from_q(q)
    np.testing.assert_allclose(wrist_q_from_pose(pose), q, atol=1e-12)
    # near +2π on roll/yaw: the solution nearest the reference, not the principal one
    q_wrapped = q + np.array([0, 0, 0, 2 * math.pi, 0, -2 * math.pi])
    np.testing.assert_allclose(wrist_q_from_pose(pose, q_ref=q_wrapped), q_wrapped, atol=1e-12)
    # the other Euler branch (r + π, π - p, y + π) when it is nearer the reference
    other = np.array([0.1, -0.2, 0.3, 0.4 + math.pi, math.pi + 0.5, 0.6 + math.pi])
    assert quat_angle(wrist_pose_from_q(other).q, pose.q) < 1e-12
    np.testing.assert_allclose(wrist_q_from_pose(pose, q_ref=other + 0.1), other, atol=1e-12)
    # pitch = +-90°: only roll -+ yaw is defined; yaw stays at the reference
    for pitch in (math.pi / 2, -math.pi / 2):
        lock = np.array([0.0, 0.0, 0.0, 0.3, pitch, 0.2])
        got = wrist_q_from_pose(wrist_pose_from_q(lock), q_ref=lock)
        np.testing.assert_allclose(got, lock, atol=1e-7)
        assert quat_angle(wrist_pose_from_q(got).q, wrist_pose_from_q(lock).q) < 1e-7
