"""Implicit joint drives, per-body friction and contact forces, the same on both engines."""

from __future__ import annotations

import numpy as np
import pytest

from resbench.tasks.geometry import Pose, quat_exp
from resbench.tasks.sim import ENGINES, make_engine
from toy_reach import TWO_LINK  # two light finger-like links on vertical axes

DT = 1.0 / 240.0

PUSHER = """<robot name="pusher">
 <link name="base"><inertial><mass value="1"/>
  <inertia ixx="1e-3" iyy="1e-3" izz="1e-3" ixy="0" ixz="0" iyz="0"/></inertial></link>
 <joint name="slide" type="prismatic"><parent link="base"/><child link="tip"/>
  <origin xyz="0 0 0.5"/><axis xyz="1 0 0"/>
  <limit lower="-1" upper="1" effort="1000" velocity="10"/></joint>
 <link name="tip"><inertial><mass value="0.1"/>
  <inertia ixx="1e-4" iyy="1e-4" izz="1e-4" ixy="0" ixz="0" iyz="0"/></inertial>
  <collision><geometry><box size="0.04 0.04 0.04"/></geometry></collision></link>
</robot>
"""
"""A horizontal prismatic joint carrying a 4 cm cube, for pushing against a wall."""


def _step_response(backend: str, urdf, kp, kd, target, steps=240):
    with make_engine(backend, dt=DT) as e:
        e.load_urdf("two", urdf, Pose.identity())
        e.set_joint_drives("two", kp, kd, force_limit=10.0)
        e.set_joint_drive_targets("two", target)
        out = []
        for _ in range(steps):
            e.step()
            out.append(e.get_joint_state("two")[0])
    return np.array(out)


def _rise_and_overshoot(x: np.ndarray, target: float) -> tuple[float, float]:
    """10–90 % rise time (s, linear interpolation between samples) and overshoot (fraction)."""
    y = x / target

    def crossing(level: float) -> float:
        k = int(np.argmax(y >= level))
        assert y[k] >= level, f"the response never reaches {level:.0%} of the step"
        if k == 0:
            return 0.0
        return (k - 1 + (level - y[k - 1]) / (y[k] - y[k - 1])) * DT

    return crossing(0.9) - crossing(0.1), float(y.max() - 1.0)


@pytest.fixture
def two_link(tmp_path):
    path = tmp_path / "two.urdf"
    path.write_text(TWO_LINK)
    return path


def test_the_same_two_joint_step_response_on_both_engines(two_link):
    """Rise time and overshoot of a 0.5 rad step on both joints agree within 10 % between
    PhysX's drives and PyBullet's motor-solved backward-Euler drive (the issue's check), for an
    underdamped response resolved by the physics rate (``ω dt ≈ 0.03``; how the agreement
    degrades at larger ``ω dt`` is measured in ``pybullet_engine.py``'s docstring)."""
    kp, kd, target = [0.05, 0.05], [0.006, 0.006], 0.5
    curves = {b: _step_response(b, two_link, kp, kd, [target, target], steps=480)
              for b in ENGINES}
    for j in range(2):
        (rise_a, over_a), (rise_b, over_b) = (
            _rise_and_overshoot(curves[b][:, j], target) for b in ENGINES)
        assert rise_a > 5 * DT, "the step must take many physics steps for the check to mean much"
        assert abs(rise_a - rise_b) <= 0.10 * max(rise_a, rise_b), (j, rise_a, rise_b)
        assert over_a > 0.01 and over_b > 0.01, "underdamped gains: both must overshoot"
        assert abs(over_a - over_b) <= 0.10 * max(over_a, over_b), (j, over_a, over_b)
        for b in ENGINES:  # settles on the target
            assert abs(curves[b][-1, j] - target) < 5e-3


@pytest.mark.parametrize("backend", ENGINES)
def test_drives_are_stable_where_an_explicit_pd_is_not(backend, two_link):
    """Stiff, heavily damped drives on 30 g links at 240 Hz: ``dt kd / m`` is far above the
    explicit PD's stability limit of 2 (≈ 4 for the outer joint), the implicit drive still
    settles on its target."""
    x = _step_response(backend, two_link, [20.0, 20.0], [1.0, 1.0], [0.3, -0.3], steps=240)
    assert np.all(np.isfinite(x))
    np.testing.assert_allclose(x[-1], [0.3, -0.3], atol=2e-3)


@pytest.mark.parametrize("backend", ENGINES)
def test_a_blocked_drive_pushes_like_a_spring(backend, tmp_path):
    """Against a static wall, the drive's steady force is ``K e`` (a spring), not its force
    limit: the property that makes grasps squeeze the same on both engines."""
    path = tmp_path / "pusher.urdf"
    path.write_text(PUSHER)
    K, limit = 200.0, 500.0
    with make_engine(backend, dt=DT) as e:
        e.load_urdf("pusher", path, Pose.identity())
        # wall face at x = 0.05; the cube's face starts at x = 0.02
        e.add_box("wall", (0.05, 0.2, 0.2), Pose(np.array([0.10, 0, 0.5]), np.array([1.0, 0, 0, 0])),
                  mass=0.0)
        e.set_joint_drives("pusher", K, 10.0, force_limit=limit)
        e.set_joint_drive_targets("pusher", [0.08])   # 5 cm into the wall
        e.step(480)
        q = e.get_joint_state("pusher")[0][0]
        force = e.net_contact_force("pusher/tip", "wall")
    assert 0.025 < q < 0.035, f"the cube should rest on the wall, q = {q}"
    expected = K * (0.08 - q)
    assert force[0] == pytest.approx(-expected, rel=0.05), (force, expected)
    assert expected < 0.05 * limit


@pytest.mark.parametrize("backend", ENGINES)
def test_drive_targets_survive_snapshot_and_restore(backend, two_link):
    with make_engine(backend, dt=DT) as e:
        e.load_urdf("two", two_link, Pose.identity())
        e.set_joint_drives("two", 0.5, 0.02)
        e.set_joint_drive_targets("two", [0.4, -0.2])
        snap = e.snapshot()
        e.step(60)
        a = e.get_joint_state("two")[0]
        e.set_joint_drive_targets("two", [-1.0, 1.0])
        e.step(30)
        e.restore(snap)
        e.step(60)
        b = e.get_joint_state("two")[0]
    np.testing.assert_allclose(a, b, atol=1e-6)


@pytest.mark.parametrize("backend", ENGINES)
def test_drive_argument_errors(backend, two_link):
    with make_engine(backend, dt=DT) as e:
        e.load_urdf("two", two_link, Pose.identity())
        with pytest.raises(ValueError, match="set_joint_drives first"):
            e.set_joint_drive_targets("two", [0.0, 0.0])
        with pytest.raises(ValueError, match=">= 0"):
            e.set_joint_drives("two", -1.0, 0.1)
        e.set_joint_drives("two", 1.0, 0.1)
        with pytest.raises(ValueError, match="2 finite numbers"):
            e.set_joint_drive_targets("two", [0.0])
        with pytest.raises(ValueError, match="2 finite numbers"):
            e.set_joint_drive_targets("two", [0.0, np.nan])


def _ramp_slide(backend: str, mu: float) -> float:
    """Distance (m) a 5 cm cube slides in 1 s down a 30° static ramp with friction ``mu``."""
    tilt = quat_exp(np.deg2rad(30.0) * np.array([0.0, 1.0, 0.0]))
    ramp = Pose(np.array([0.0, 0.0, 0.5]), tilt)
    cube = ramp * Pose(np.array([0.0, 0.0, 0.05 + 0.025]), np.array([1.0, 0, 0, 0]))
    with make_engine(backend, dt=DT) as e:
        e.add_box("ramp", (0.5, 0.2, 0.05), ramp, mass=0.0)
        e.add_box("cube", (0.025, 0.025, 0.025), cube, mass=0.2)
        e.set_friction("ramp", mu)
        e.set_friction("cube", mu)
        e.step(240)
        moved = float(np.linalg.norm(e.get_body_pose("cube").p - cube.p))
        force = e.net_contact_force("cube", "ramp")
    return moved, force


@pytest.mark.parametrize("backend", ENGINES)
def test_set_friction_decides_whether_a_cube_slides_down_a_ramp(backend):
    """tan 30° = 0.577: the cube slides with μ = 0.2 (a ≈ g (sin 30° − 0.2 cos 30°) = 3.2 m/s²,
    ≈ 1.6 m in 1 s, off the 0.5 m ramp) and sticks with μ = 1.0, where the ramp's normal force
    is ``m g cos 30°`` along the ramp's normal (friction carries the rest of the weight)."""
    slid, _ = _ramp_slide(backend, 0.2)
    stuck, force = _ramp_slide(backend, 1.0)
    assert slid > 0.3
    assert stuck < 0.005
    normal = np.array([np.sin(np.deg2rad(30.0)), 0.0, np.cos(np.deg2rad(30.0))])
    np.testing.assert_allclose(force, 0.2 * 9.81 * np.cos(np.deg2rad(30.0)) * normal, atol=0.03)


FOLDING = """<robot name="fold">
 <link name="base"><inertial><mass value="1"/>
  <inertia ixx="1e-3" iyy="1e-3" izz="1e-3" ixy="0" ixz="0" iyz="0"/></inertial>
  <collision><origin xyz="0.1 0 0"/><geometry><box size="0.04 0.04 0.04"/></geometry></collision></link>
 <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/>
  <origin xyz="0 0 0.3"/><axis xyz="0 1 0"/><limit lower="-3" upper="3" effort="100" velocity="10"/></joint>
 <link name="l1"><inertial><mass value="0.1"/>
  <inertia ixx="1e-4" iyy="1e-4" izz="1e-4" ixy="0" ixz="0" iyz="0"/></inertial></link>
 <joint name="j2" type="fixed"><parent link="l1"/><child link="l2"/><origin xyz="0.1 0 -0.3"/></joint>
 <link name="l2"><inertial><mass value="0.1"/>
  <inertia ixx="1e-4" iyy="1e-4" izz="1e-4" ixy="0" ixz="0" iyz="0"/></inertial>
  <collision><geometry><box size="0.04 0.04 0.04"/></geometry></collision></link>
</robot>
"""
"""At ``q = 0`` the box of ``l2`` (a grandchild of the base, through a fixed joint) sits on the
base's box."""


@pytest.mark.parametrize("backend", ENGINES)
@pytest.mark.parametrize("self_collision", [False, True])
def test_self_collision_is_a_load_option(backend, self_collision, tmp_path):
    path = tmp_path / "fold.urdf"
    path.write_text(FOLDING)
    with make_engine(backend, dt=DT) as e:
        e.load_urdf("fold", path, Pose(np.array([0.0, 0, 0.6]), np.array([1.0, 0, 0, 0])),
                    self_collision=self_collision)
        e.set_joint_state("fold", [0.0])
        e.step()
        touching = bool(e.contacts("fold/l2", "fold/base"))
    assert touching == self_collision
