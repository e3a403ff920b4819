"""The compiled 1 kHz kernels equal the numpy form of their formulas (``impedance``, ``friction``
docstrings), and ``log3`` equals pinocchio's, on random states of the real Panda model."""

import numpy as np
import pinocchio as pin
import pytest

from resbench.tasks.control.friction import JointFriction, PlantJointFriction
from resbench.tasks.control.impedance import CartesianImpedanceController, ImpedanceGains
from resbench.tasks.control.kernels import log3
from resbench.tasks.geometry import Pose, quat_normalize, quat_to_matrix
from resbench.tasks.robots.model import RobotModel
from resbench.tasks.robots.panda import (PANDA_ARM_JOINTS, PANDA_READY, PANDA_TORQUE_LIMITS,
                                         HeldBlock, build_panda_urdf)


def _rotation(rng, angle=None):
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    th = rng.uniform(0, np.pi) if angle is None else angle
    return pin.exp3(th * axis)


@pytest.mark.parametrize("angle", [None, 0.0, 1e-7, 1e-5, 0.3, np.pi - 1e-2, np.pi - 1e-4,
                                   np.pi - 1e-7])
def test_log3_matches_pinocchio(angle):
    rng = np.random.default_rng(3)
    out = np.empty(3)
    for _ in range(50):
        R = _rotation(rng, angle)
        log3(R, out)
        ref = pin.log3(R)
        if np.linalg.norm(ref) > np.pi - 1e-3:   # at π, ±axis are the same rotation
            assert np.allclose(pin.exp3(out), R, atol=1e-7)
            assert np.linalg.norm(out) == pytest.approx(np.linalg.norm(ref), abs=1e-7)
        else:
            assert np.allclose(out, ref, atol=1e-10), (out, ref)


def _panda_urdf():
    return build_panda_urdf(HeldBlock((0.015, 0.015, 0.04), 0.0, 0.015))


@pytest.fixture(scope="module")
def model():
    return RobotModel(_panda_urdf(), "held_block", list(PANDA_ARM_JOINTS))


def _reference_torque(c: CartesianImpedanceController, q, qd):
    """τ = Jᵀ(K e − D ẋ) + N (k_n (q_n − q) − d_n q̇) + g(q), clipped: the law as written."""
    p, R, J = c.model.kinematics(q)
    e = np.concatenate([c.p_des - p, pin.log3(c.R_des @ R.T)])
    g = c.gains
    tau = J.T @ (c.K @ e - c.D @ (J @ qd)) + c.model.gravity(q) \
        + c.N @ (g.nullspace_stiffness * (c.posture - q) - g.nullspace_damping * qd)
    return np.clip(tau, -c.tau_max, c.tau_max)


def test_impedance_kernel_equals_the_law(model):
    rng = np.random.default_rng(0)
    c = CartesianImpedanceController(model, ImpedanceGains(translational_stiffness=800.0,
                                                           nullspace_stiffness=5.0),
                                     torque_limits=PANDA_TORQUE_LIMITS)
    clipped = 0
    for _ in range(200):
        q0 = PANDA_READY + rng.uniform(-0.4, 0.4, 7)
        c.posture = q0 + rng.uniform(-0.2, 0.2, 7)
        target = Pose(model.frame_pose(q0).p + rng.uniform(-0.05, 0.05, 3),
                      quat_normalize(rng.normal(size=4)))
        c.set_target(target, q0)
        q = q0 + rng.uniform(-0.05, 0.05, 7)
        qd = rng.uniform(-1.0, 1.0, 7)
        tau = c.torque(q, qd)
        ref = _reference_torque(c, q, qd)
        assert np.allclose(tau, ref, rtol=1e-10, atol=1e-9), (tau, ref)
        clipped += int(np.any(np.abs(ref) >= c.tau_max))
    assert clipped > 0   # the clip is exercised, not only the linear part
    assert np.allclose(c.R_des, quat_to_matrix(target.q))


def test_friction_kernel_equals_its_formula():
    rng = np.random.default_rng(1)
    fr = JointFriction()
    dt = 1e-3
    f = PlantJointFriction(fr, dt)
    b, fc, vs = np.array(fr.viscous), np.array(fr.coulomb), fr.stribeck_velocity
    for _ in range(100):
        minv = rng.uniform(0.5, 200.0, 7)
        f.refresh(minv)
        qd = rng.normal(scale=rng.choice([1e-3, 1e-2, 1.0]), size=7)
        th = np.tanh(qd / vs)
        explicit = -(b * qd + fc * th)
        ref = explicit / (1.0 + dt * minv * (b + fc / vs * (1.0 - th ** 2)))
        assert np.allclose(f.torque(qd), ref, rtol=1e-12, atol=1e-15)


def test_implicit_friction_never_reverses_a_joint_within_a_step():
    """On a joint whose response makes the explicit law overshoot (dt · c · M⁻¹ > 2), the linearly
    implicit friction only slows it: q̇ keeps its sign and shrinks; the explicit law flips it."""
    fr = JointFriction()
    dt, minv = 1e-3, np.full(7, 150.0)     # dt · (f_c / v_s) · M⁻¹ ≥ 3 on every joint
    f = PlantJointFriction(fr, dt)
    f.refresh(minv)
    fc, vs, b = np.array(fr.coulomb), fr.stribeck_velocity, np.array(fr.viscous)
    qd = np.full(7, 2e-3)
    explicit_next = qd + dt * minv * (-(b * qd + fc * np.tanh(qd / vs)))
    assert np.all(explicit_next < 0), explicit_next          # the explicit law reverses it
    for _ in range(20):
        nxt = qd + dt * minv * f.torque(qd)
        assert np.all(nxt > 0) and np.all(nxt < qd)
        qd = nxt


@pytest.mark.parametrize("backend", ["pybullet", "sapien"])
def test_warm_up_compiles_the_signatures_the_controller_uses(backend):
    """After ``warm_up``, a block-insertion step on either engine compiles nothing new: the
    law, the friction and the fused arm torque (with each engine's joint-state dtype)."""
    from resbench.tasks.control import kernels
    from resbench.tasks.env import TaskEnv

    def signatures():
        return {k: list(f.signatures) for k, f in
                (("law", kernels.impedance_torque), ("friction", kernels.add_friction),
                 ("arm", kernels.arm_torque))}

    kernels.warm_up()
    before = signatures()
    env = TaskEnv("block-insertion", backend)
    try:
        obs, _ = env.reset(seed=0)
        env.step(np.asarray(obs[:7], dtype=np.float64))
    finally:
        env.close()
    after = signatures()
    assert after == before and all(before.values()), (before, after)
    assert len(before["arm"]) == 2, before          # float64 (PyBullet) and float32 (SAPIEN)


def test_chain_terms_equal_pinocchio(model):
    """The frame's pose, world-aligned Jacobian and g(q) of ``chain_terms`` on the chain read
    from the pinocchio model equal pinocchio's own calls, on random configurations."""
    from resbench.tasks.control.impedance import ChainModel
    from resbench.tasks.control.kernels import chain_terms

    chain = ChainModel.from_pinocchio(model)
    assert chain is not None and chain.P.shape == (7, 4, 4)
    rng = np.random.default_rng(7)
    J, H, g = np.empty((6, 7)), np.empty((4, 4)), np.empty(7)
    for _ in range(200):
        q = rng.uniform(-2.9, 2.9, 7)
        J_ref = pin.computeFrameJacobian(model.model, model.data, q, model.frame_id,
                                         pin.ReferenceFrame.LOCAL_WORLD_ALIGNED).copy()
        H_ref = model.data.oMf[model.frame_id].homogeneous.copy()
        g_ref = pin.computeGeneralizedGravity(model.model, model.data, q).copy()
        chain_terms(q, chain.P, chain.F, chain.mass, chain.lever, chain.gravity, J, H, g)
        assert np.allclose(J, J_ref, rtol=0, atol=1e-12), (J, J_ref)
        assert np.allclose(H, H_ref, rtol=0, atol=1e-12), (H, H_ref)
        assert np.allclose(g, g_ref, rtol=1e-12, atol=1e-11), (g, g_ref)
        assert np.abs(g_ref).max() > 1.0          # gravity is exercised, not only zero


def test_fused_torque_equals_the_pinocchio_calls_and_takes_float32(model, monkeypatch):
    """The controller's hot-loop torque on the chain (one compiled call) equals the form with
    pinocchio's calls at every step; its float32 input gives the same bits as that input
    widened, and ``float32_out`` is its result as float32. A frame off the last joint is not a
    chain: the pinocchio form is used."""
    from resbench.tasks.control import impedance

    c = CartesianImpedanceController(model, torque_limits=PANDA_TORQUE_LIMITS)
    c.posture = PANDA_READY.copy()
    c.set_target(Pose(model.frame_pose(PANDA_READY).p + 0.02, np.array([0.0, 1.0, 0.0, 0.0])),
                 PANDA_READY)
    friction = PlantJointFriction(JointFriction(), 1e-3)
    friction.refresh(np.full(7, 3.0))
    fused = c.torque_fn(friction.packed)
    assert fused.float32_out.dtype == np.float32
    with monkeypatch.context() as m:
        m.setattr(impedance.ChainModel, "from_pinocchio", classmethod(lambda cls, robot: None))
        calls = c.torque_fn(friction.packed)
    assert not hasattr(calls, "float32_out")
    rng = np.random.default_rng(11)
    for _ in range(200):
        q = (PANDA_READY + rng.uniform(-0.5, 0.5, 7)).astype(np.float32)
        qd = rng.normal(0, 0.5, 7).astype(np.float32)
        ref = calls(q.astype(np.float64), qd.astype(np.float64))
        tau = fused(q, qd)
        assert np.allclose(tau, ref, rtol=1e-10, atol=1e-9), (tau, ref)
        assert np.array_equal(fused.float32_out, tau.astype(np.float32))
        assert np.array_equal(fused(q.astype(np.float64), qd.astype(np.float64)), tau)
    off_chain = RobotModel(_panda_urdf(), "panda_link5", list(PANDA_ARM_JOINTS))
    assert impedance.ChainModel.from_pinocchio(off_chain) is None


def test_fused_kernel_is_impedance_then_friction_bit_for_bit():
    from resbench.tasks.control.kernels import (add_friction, friction_size,
                                                impedance_friction_torque, impedance_torque,
                                                set_point_size)
    g = np.random.default_rng(5)
    n = 7
    J, H = g.normal(size=(6, n)), np.eye(4)
    H[:3, 3] = g.normal(size=3)
    grav, q, qd = g.normal(size=n), g.normal(size=n), g.normal(0, 0.05, size=n)
    S, C = g.normal(size=set_point_size(n)), np.r_[np.full(6, 300.0), np.full(n, 50.0)]
    b, fc, c1, c2 = (np.abs(g.normal(size=n)) for _ in range(4))
    c1 += 1.0
    inv_vs = 100.0
    want = np.empty(n)
    impedance_torque(J, H, grav, q, qd, S, C, want)
    add_friction(want, qd, b, fc, inv_vs, c1, c2)
    fr = np.zeros(friction_size(n))
    fr[:n], fr[n:2 * n], fr[2 * n:3 * n], fr[3 * n:4 * n], fr[4 * n] = b, fc, c1, c2, inv_vs
    got = np.empty(n)
    impedance_friction_torque(J, H, grav, q, qd, S, C, fr, got)
    assert np.array_equal(got, want)
