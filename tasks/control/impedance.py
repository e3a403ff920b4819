"""Cartesian impedance control of a torque-controlled arm (the Panda), run at 1 kHz.

Control law (Ott, "Cartesian Impedance Control of Redundant and Flexible-Joint Robots", 2008,
eq. 3.14 with the null-space term of eq. 3.22; the form used by franka_ros's
``cartesian_impedance_example_controller``):

    e   = [p_des − p ;  log(R_des Rᵀ)]                       (6,)  position / rotation-vector error
    ẋ   = J(q) q̇                                             (6,)  [v; ω], world-aligned
    τ   = Jᵀ (K e − D ẋ)  +  N(q) (k_n (q_n − q) − d_n q̇)  +  g(q)
    N   = I − Jᵀ J⁺ᵀ,   J⁺ = Jᵀ (J Jᵀ + λ I)⁻¹               null-space projector (damped pinv)

K = diag(k_p I₃, k_o I₃). Damping by the "factorization design" (Albu-Schäffer et al. 2003):
D = ζ (Λ^½ K^½ + K^½ Λ^½), Λ = (J M⁻¹ Jᵀ)⁻¹ the model's task-space inertia, so ζ = 1 is critical
damping along every task direction. D and the null-space projector N are refreshed each time a
new set-point arrives (10 Hz): they change little over 100 ms, and refreshing them at 1 kHz would
cost a mass-matrix factorisation and a 6×6 solve in the hot loop. J, e, ẋ and g(q) are computed
at every 1 kHz step.

J, g, M come from the controller's own model (``RobotModel``, pinocchio), never from the
simulator. The model does not know the held object's mass (unless declared) nor the joints'
friction, so a low-gain controller leaves the real, load-dependent tracking error.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from scipy.linalg import sqrtm

from resbench.tasks.control.kernels import (arm_torque, impedance_friction_torque,
                                            impedance_torque, pack_chain, set_point_size)
from resbench.tasks.geometry import Pose, quat_to_matrix
from resbench.tasks.robots.model import RobotModel


@dataclass(frozen=True)
class ImpedanceGains:
    """Gains of the Cartesian impedance controller. The defaults are the benchmark's *low gain*.

    Low gain means compliant: franka_ros's interactive impedance example lets users set
    0–400 N/m and 0–30 N·m/rad, and compliant insertion/teaching setups sit in the low hundreds.
    With the held block's 0.5 kg unmodelled, 300 N/m leaves ≈ 16 mm of static sag, i.e. the
    millimetre-to-centimetre tracking error the residual has to correct.
    """

    translational_stiffness: float = 300.0
    """k_p, N/m, the same along x, y, z."""
    rotational_stiffness: float = 20.0
    """k_o, N·m/rad, the same about x, y, z."""
    damping_ratio: float = 1.0
    """ζ of the task-space damping; 1 = critically damped."""
    nullspace_stiffness: float = 2.0
    """k_n, N·m/rad, pull towards the posture q_n inside the null space."""
    nullspace_damping: float = 0.5
    """d_n, N·m·s/rad, joint damping inside the null space."""
    pinv_damping: float = 1e-4
    """λ of the damped pseudo-inverse in the null-space projector."""

    def __post_init__(self) -> None:
        for name in ("translational_stiffness", "rotational_stiffness", "damping_ratio"):
            if not getattr(self, name) > 0:
                raise ValueError(f"gains.{name} = {getattr(self, name)!r} must be > 0")
        for name in ("nullspace_stiffness", "nullspace_damping", "pinv_damping"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"gains.{name} = {getattr(self, name)!r} must be >= 0")


class CartesianImpedanceController:
    """τ = Jᵀ(K e − D ẋ) + N (k_n (q_n − q) − d_n q̇) + g(q), see the module docstring.

    Usage: ``set_target(pose, q)`` at the policy rate (10 Hz), ``torque(q, qd)`` at 1 kHz.
    The null-space posture ``posture`` is read by ``set_target`` (set it before).
    ``torque_limits`` (n,) N·m are the robot's joint torque limits; every torque is clipped to
    them.
    """

    def __init__(self, model: RobotModel, gains: ImpedanceGains = ImpedanceGains(), *,
                 torque_limits, posture: np.ndarray | None = None):
        self.model = model
        self.gains = gains
        self.tau_max = np.asarray(torque_limits, dtype=float)
        if self.tau_max.shape != (model.n,):
            raise ValueError(f"torque_limits has shape {self.tau_max.shape}, expected ({model.n},)")
        self.K = np.diag([gains.translational_stiffness] * 3 + [gains.rotational_stiffness] * 3)
        self._k_sqrt = np.sqrt(np.diag(self.K))
        self.D = np.zeros((6, 6))
        self.posture = None if posture is None else np.asarray(posture, dtype=float)
        self.p_des = np.zeros(3)
        self.R_des = np.eye(3)
        self._eye_n = np.eye(model.n)
        self._lam = gains.pinv_damping * np.eye(6)
        self._k_diag = np.diag(self.K).copy()
        self.N = np.eye(model.n)
        self._S = np.zeros(set_point_size(model.n))
        self._C = np.concatenate([self._k_diag, self.tau_max])
        # A reference into the model's data: pinocchio updates it in place at every call that
        # computes the frame's placement (``data.oMf`` itself converts all 24 frames, ≈ 3 µs).
        self._oMf = model.data.oMf[model.frame_id]

    def set_target(self, target: Pose, q: np.ndarray) -> None:
        """New set-point (world frame); refreshes D and N at the current ``q``."""
        self.p_des = np.asarray(target.p, dtype=float).copy()
        self.R_des = quat_to_matrix(target.q)
        if self.posture is None:
            self.posture = np.array(q, dtype=float)
        _, _, J = self.model.kinematics(q)
        M = self.model.mass_matrix(q)
        # Λ = (J M⁻¹ Jᵀ)⁻¹, D = ζ (Λ^½ K^½ + K^½ Λ^½)  (factorization design)
        lam = np.linalg.inv(J @ np.linalg.solve(M, J.T))
        lam_sqrt = np.real(sqrtm(0.5 * (lam + lam.T)))
        ks = np.diag(self._k_sqrt)
        self.D = self.gains.damping_ratio * (lam_sqrt @ ks + ks @ lam_sqrt)
        # N = I − Jᵀ J⁺ᵀ,  J⁺ᵀ = (J Jᵀ + λI)⁻¹ J
        self.N = self._eye_n - J.T @ np.linalg.solve(J @ J.T + self._lam, J)
        # The null-space term N (k_n (q_n − q) − d_n q̇) = c₀ − N_k q − N_d q̇, held with N;
        # everything the 1 kHz kernel needs, packed (``kernels`` module docstring).
        g, n = self.gains, self.model.n
        nk = g.nullspace_stiffness * self.N
        S = self._S
        S[0:3] = self.p_des
        S[3:12] = self.R_des.reshape(-1)
        S[12:48] = self.D.reshape(-1)
        S[48:48 + n] = nk.dot(self.posture)
        S[48 + n:48 + n + n * n] = nk.reshape(-1)
        S[48 + n + n * n:] = (g.nullspace_damping * self.N).reshape(-1)

    def torque(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """Joint torques (n,) N·m for the measured state ``q``, ``qd`` (n,); clipped to limits.

        The 1 kHz hot loop: one pinocchio call for the frame's pose and Jacobian, one for g(q),
        and the law itself in one compiled kernel (``resbench.tasks.control.kernels``).
        """
        m = self.model
        J = pin.computeFrameJacobian(m.model, m.data, q, m.frame_id, m._ref)  # also updates oMf
        g = pin.computeGeneralizedGravity(m.model, m.data, q)
        tau = np.empty(m.n)
        impedance_torque(J, self._oMf.homogeneous, g, q, qd, self._S, self._C, tau)
        return tau

    def torque_fn(self, friction: np.ndarray):
        """``f(q, qd)``: ``torque(q, qd)`` plus the plant friction packed in ``friction``
        (``kernels.impedance_friction_torque``; read at each call, so refreshing it in place
        takes effect), with every lookup bound once: the arm's hot loop.

        Where the model is a serial chain of revolute joints about their z axes with the frame
        on the last one (the Panda), the frame's pose, Jacobian and g(q) come from
        ``kernels.chain_terms`` on the chain read once from the pinocchio model
        (``ChainModel``), in the same compiled call as the law: one dispatch per step instead of
        three. Otherwise they come from pinocchio's calls at every step. The chain form accepts
        float32 ``q``, ``qd`` (widened exactly) and also writes its result as float32 into
        ``f.float32_out`` (what a float32 engine is sent; ``Engine.torque_loop``)."""
        m = self.model
        S, C, empty = self._S, self._C, np.empty
        chain = ChainModel.from_pinocchio(m)
        if chain is not None:
            packed = chain.packed()
            qf = np.empty(m.n, dtype=np.float32)
            fused, n = arm_torque, m.n

            def f(q: np.ndarray, qd: np.ndarray) -> np.ndarray:
                tau = empty(n)
                fused(q, qd, packed, S, C, friction, tau, qf)
                return tau
            f.float32_out = qf
            return f
        model, data, fid, ref, n = m.model, m.data, m.frame_id, m._ref, m.n
        jac, grav = pin.computeFrameJacobian, pin.computeGeneralizedGravity
        oMf, kernel = self._oMf, impedance_friction_torque

        def f(q: np.ndarray, qd: np.ndarray) -> np.ndarray:
            J = jac(model, data, q, fid, ref)                 # also updates oMf
            tau = empty(n)
            kernel(J, oMf.homogeneous, grav(model, data, q), q, qd, S, C, friction, tau)
            return tau
        return f


@dataclass(frozen=True)
class ChainModel:
    """A pinocchio model's serial chain of revolute-z joints, as ``kernels.chain_terms`` reads
    it: the joints' placements ``P`` (n, 4, 4), the controlled frame's placement ``F`` (4, 4) in
    the last joint's frame, each joint body's ``mass`` (n,) and centre of mass ``lever`` (n, 3),
    and ``gravity`` (3,). All read from pinocchio's model (``RobotModel.model``)."""

    P: np.ndarray
    F: np.ndarray
    mass: np.ndarray
    lever: np.ndarray
    gravity: np.ndarray

    @classmethod
    def from_pinocchio(cls, robot: RobotModel) -> "ChainModel | None":
        """The chain of ``robot``'s model, or None where it is not one (a joint that is not a
        revolute joint about its z axis, a branch, or the frame not on the last joint)."""
        model, n = robot.model, robot.n
        if model.njoints != n + 1 or model.frames[robot.frame_id].parentJoint != n:
            return None
        for i in range(1, n + 1):
            if model.parents[i] != i - 1 or model.joints[i].shortname() != "JointModelRZ":
                return None
        return cls(
            P=np.ascontiguousarray([model.jointPlacements[i].homogeneous for i in range(1, n + 1)]),
            F=np.ascontiguousarray(model.frames[robot.frame_id].placement.homogeneous),
            mass=np.array([model.inertias[i].mass for i in range(1, n + 1)]),
            lever=np.ascontiguousarray([model.inertias[i].lever for i in range(1, n + 1)]),
            gravity=np.array(model.gravity.linear, dtype=float))

    def packed(self) -> np.ndarray:
        """The chain as ``kernels.arm_torque`` reads it (``kernels.pack_chain``)."""
        return pack_chain(self.P, self.F, self.mass, self.lever, self.gravity)
