"""The engine boundary: every engine must pass the same physical checks."""

from __future__ import annotations

import importlib.metadata
import subprocess
import sys

import numpy as np
import pytest

from resbench.tasks.geometry import Pose, quat_angle, yaw_quat
from resbench.tasks.robots.panda import PANDA_HOME_Q, HeldBlock, build_panda_urdf
from resbench.tasks.sim import (

    ENGINES,
    Camera,
    RenderUnavailable,
    UnknownEngineError,
    UnknownNameError,
    engine_class,
    engine_version,
    make_engine,
)

G = 9.81
UP = np.array([1.0, 0.0, 0.0, 0.0])

pytestmark = pytest.mark.usefixtures("_cache")  # every test of the module: a fresh asset cache


def at(x, y, z, q=UP) -> Pose:
    return Pose(np.array([x, y, z], dtype=float), np.asarray(q, dtype=float))


@pytest.fixture(scope="module")
def panda_urdf(_cache):
    return build_panda_urdf(HeldBlock((0.02, 0.02, 0.04), mass=0.2, grasp_depth=0.01))


@pytest.fixture(params=ENGINES)
def engine(request):
    e = make_engine(request.param, dt=1e-3)
    yield e
    e.close()


# ------------------------------------------------------------------------------- resolution
def test_importing_the_boundary_imports_no_engine():
    code = ("import sys, resbench.tasks.sim as s; s.engine_version('sapien'); "
            "bad = [m for m in ('pybullet', 'sapien') if m in sys.modules]; "
            "assert not bad, bad")
    subprocess.run([sys.executable, "-c", code], check=True)


def test_unknown_engine_suggests_close_names():
    with pytest.raises(UnknownEngineError, match="Did you mean 'pybullet'") as info:
        make_engine("pybulet")
    assert isinstance(info.value, ValueError)
    with pytest.raises(UnknownEngineError, match="'sapien'"):
        engine_version("sapein")
    with pytest.raises(UnknownEngineError, match="Available engines: pybullet, sapien"):
        make_engine("mujoco")


@pytest.mark.parametrize("name", ENGINES)
def test_engine_version_from_metadata(name):
    assert engine_version(name) == importlib.metadata.version(name)
    assert engine_class(name).name == name


def test_engine_reports_its_version(engine):
    assert engine.version == engine_version(engine.name)
    assert engine.dt == 1e-3


def test_unknown_body_name_suggests_close_names(engine):
    engine.add_box("cube", [0.1] * 3, at(0, 0, 1), 1.0)
    with pytest.raises(UnknownNameError, match="Did you mean 'cube'"):
        engine.get_body_pose("cuve")
    with pytest.raises(ValueError, match="already used"):
        engine.add_box("cube", [0.1] * 3, at(0, 0, 2), 1.0)


# ---------------------------------------------------------------------------------- physics
def test_free_fall_matches_half_g_t_squared(engine):
    engine.add_box("box", [0.05, 0.05, 0.05], at(0.3, -0.2, 2.0), mass=0.7)
    steps = 300
    engine.step(steps)
    t = steps * engine.dt
    drop = 2.0 - engine.get_body_pose("box").p[2]
    assert drop == pytest.approx(0.5 * G * t**2, rel=0.01)
    v, w = engine.get_body_velocity("box")
    assert v[2] == pytest.approx(-G * t, rel=0.01)
    np.testing.assert_allclose(w, 0.0, atol=1e-6)


def test_contact_normal_force_equals_weight(engine):
    mass = 0.5
    engine.add_box("table", [0.1, 0.1, 0.05], at(0, 0, 0.05), mass=0.0)
    engine.add_box("cube", [0.03, 0.03, 0.03], at(0, 0, 0.1 + 0.03 + 0.002), mass=mass)
    engine.add_box("far", [0.03, 0.03, 0.03], at(1.0, 0, 1.0), mass=0.0)
    engine.step(500)
    contacts = engine.contacts("cube", "table")
    assert contacts, "a box resting on another must be in contact"
    assert sum(c.normal_force for c in contacts) == pytest.approx(mass * G, rel=0.05)
    for c in contacts:  # normal from b (table) to a (cube): +z
        np.testing.assert_allclose(c.normal, [0, 0, 1], atol=1e-3)
        assert abs(c.separation) < 5e-3
        assert c.point.shape == (3,)
    flipped = engine.contacts("table", "cube")
    np.testing.assert_allclose(flipped[0].normal, [0, 0, -1], atol=1e-3)
    assert engine.contacts("cube", "far") == []
    assert engine.in_contact("cube", "table") and engine.in_contact("table", "cube")
    assert not engine.in_contact("cube", "far")


def test_compound_body_rests_on_ground_and_round_trips_its_pose(engine):
    engine.add_ground()
    # a 10 cm block with a 4 cm square hole: floor + 4 walls, COM off the body origin
    walls = [((0.05, 0.05, 0.005), at(0, 0, 0.005)),
             ((0.05, 0.015, 0.025), at(0, 0.035, 0.035)),
             ((0.05, 0.015, 0.025), at(0, -0.035, 0.035)),
             ((0.015, 0.02, 0.025), at(0.035, 0, 0.035)),
             ((0.015, 0.02, 0.025), at(-0.035, 0, 0.035))]
    engine.add_compound_boxes("hole", walls, at(0.2, 0.1, 0.003, yaw_quat(0.3)), mass=0.4)
    target = at(0.5, -0.1, 0.002, yaw_quat(-0.7))
    engine.set_body_pose("hole", target)
    got = engine.get_body_pose("hole")
    np.testing.assert_allclose(got.p, target.p, atol=1e-6)
    assert quat_angle(got.q, target.q) < 1e-5
    engine.step(300)
    rest = engine.get_body_pose("hole")
    assert rest.p[2] == pytest.approx(0.0, abs=2e-3)  # the floor's bottom face on the ground
    assert quat_angle(rest.q, target.q) < 1e-2
    v, w = engine.get_body_velocity("hole")
    assert np.linalg.norm(v) < 1e-2 and np.linalg.norm(w) < 1e-1


def test_joint_state_round_trips(engine, panda_urdf):
    engine.load_urdf("panda", panda_urdf, at(0, 0, 0))
    assert engine.joint_names("panda") == [f"panda_joint{i}" for i in range(1, 8)]
    rng = np.random.default_rng(1)
    q = PANDA_HOME_Q + rng.uniform(-0.2, 0.2, 7)
    qd = rng.uniform(-0.5, 0.5, 7)
    engine.set_joint_state("panda", q, qd)
    q_got, qd_got = engine.get_joint_state("panda")
    assert q_got.shape == (7,) and qd_got.shape == (7,) and q_got.dtype == np.float64
    np.testing.assert_allclose(q_got, q, atol=1e-6)  # PhysX stores float32
    np.testing.assert_allclose(qd_got, qd, atol=1e-6)
    with pytest.raises(ValueError, match=r"shape \(7,\)"):
        engine.set_joint_state("panda", q[:6])


def test_link_velocity_is_that_of_the_link_origin(engine, panda_urdf):
    engine.load_urdf("panda", panda_urdf, at(0, 0, 0))
    engine.set_joint_state("panda", PANDA_HOME_Q, np.full(7, 0.4))
    link = "held_block"  # its origin is 8 cm from its COM: a COM velocity would be off
    p0 = engine.get_link_pose("panda", link).p
    engine.step(1)
    p1 = engine.get_link_pose("panda", link).p
    v1, w1 = engine.get_link_velocity("panda", link)
    assert v1.shape == (3,) and w1.shape == (3,)
    # both engines integrate semi-implicitly (x1 = x0 + dt v1); the COM velocity differs by ~2 cm/s
    np.testing.assert_allclose((p1 - p0) / engine.dt, v1, atol=1e-3)


def test_pd_targets_converge(panda_urdf):
    import pinocchio as pin

    model = pin.buildModelFromUrdf(str(panda_urdf))
    data = model.createData()
    for name in ENGINES:
        engine = engine_class(name)(dt=1e-3, gravity=(0.0, 0.0, 0.0))
        engine.load_urdf("panda", panda_urdf, at(0, 0, 0))
        q0 = PANDA_HOME_Q.copy()
        engine.set_joint_state("panda", q0)
        target = q0 + np.array([0.2, -0.15, 0.1, 0.2, -0.2, 0.15, 0.3])
        m = np.diag(pin.crba(model, data, target))
        kp = 100.0 * m  # natural frequency 10 rad/s per joint
        kd = 2.0 * np.sqrt(kp * m)  # critically damped
        engine.set_joint_pd_targets("panda", target, kp, kd)
        engine.step(1500)
        q, qd = engine.get_joint_state("panda")
        np.testing.assert_allclose(q, target, atol=2e-3, err_msg=name)
        np.testing.assert_allclose(qd, 0.0, atol=2e-2, err_msg=name)
        engine.close()


def test_snapshot_restore_reproduces_a_trajectory(engine, panda_urdf):
    engine.add_ground()
    engine.load_urdf("panda", panda_urdf, at(0, 0, 0))
    engine.add_box("cube", [0.03] * 3, at(0.5, 0.0, 0.2), mass=0.3)
    engine.set_joint_state("panda", PANDA_HOME_Q)
    engine.set_joint_torques("panda", np.array([2.0, 20.0, 0.0, -15.0, 0.0, 1.0, 0.1]))
    engine.step(100)  # the cube is falling, will hit the ground

    def rollout():
        traj = []
        for k in range(250):
            if k == 120:
                engine.set_joint_torques("panda", np.array([0.0, 30.0, 1.0, -10.0, 0.5, 0.0, 0.0]))
            engine.step(1)
            q, qd = engine.get_joint_state("panda")
            traj.append(np.concatenate([q, qd, engine.get_body_pose("cube").to_array()]))
        return np.array(traj)

    snap = engine.snapshot()
    first = rollout()
    engine.restore(snap)
    second = rollout()
    np.testing.assert_allclose(second, first, atol=1e-9, rtol=0)
    assert engine.contacts("cube", "ground"), "the trajectory should include the cube landing"


def test_torque_is_held_between_steps(engine, panda_urdf):
    engine.load_urdf("panda", panda_urdf, at(0, 0, 0))
    tau = np.array([1.0, 25.0, 0.0, -12.0, 0.0, 1.0, 0.0])
    engine.set_joint_state("panda", PANDA_HOME_Q)
    snap = engine.snapshot()
    engine.set_joint_torques("panda", tau)
    engine.step(20)
    held = engine.get_joint_state("panda")[0]
    engine.restore(snap)
    for _ in range(20):
        engine.set_joint_torques("panda", tau)
        engine.step(1)
    np.testing.assert_allclose(engine.get_joint_state("panda")[0], held, atol=1e-12)


# ---------------------------------------------------------------------------------- render
CAMERA = Camera("front", eye=(1.0, 0.6, 0.8), target=(0.0, 0.0, 0.1), width=96, height=64)


def test_render_without_renderer_raises(engine):
    assert not engine.can_render
    with pytest.raises(RenderUnavailable, match="render=False"):
        engine.render(CAMERA)


@pytest.mark.parametrize("name", ENGINES)
def test_render_returns_an_image_or_says_what_is_missing(name):
    try:
        engine = make_engine(name, render=True)
    except RenderUnavailable as e:
        assert name == "sapien", "PyBullet's TinyRenderer needs no device"
        assert "Vulkan" in str(e) and "lavapipe" in str(e) and "24.3" in str(e)
        return
    try:
        engine.add_ground()
        engine.add_box("cube", [0.1] * 3, at(0, 0, 0.1), mass=1.0, color=(0.9, 0.1, 0.1, 1.0))
        img = engine.render(CAMERA)
        assert img.shape == (64, 96, 3) and img.dtype == np.uint8
        assert img.std() > 1.0, "the image should not be constant"
    finally:
        engine.close()


def test_solver_choice_is_checked():
    from resbench.tasks.sim import make_engine
    with pytest.raises(ValueError, match="no solver 'tgs'"):
        make_engine("pybullet", solver="tgs")          # PyBullet's solver is a PGS only
    for name in ("pybullet", "sapien"):
        with pytest.raises(ValueError, match="no solver 'newton'"):
            make_engine(name, solver="newton")
        make_engine(name, solver="pgs").close()
    make_engine("sapien", solver="tgs").close()
