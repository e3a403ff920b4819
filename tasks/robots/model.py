"""The controller's own robot model: kinematics and dynamics from pinocchio on the robot's URDF.

A real Panda's controller computes its Jacobian and gravity torques from its own model, not from
the simulator; so do we, on both engines, from the same URDF the engines load. What the model
leaves out (the held object's mass when it is not declared, the joints' friction) is exactly what
makes a low-gain controller track with real error.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin

from resbench.tasks.geometry import Pose, matrix_to_quat, quat_to_matrix


class RobotModel:
    """Pinocchio model of a fixed-base arm with one controlled frame.

    Args:
        urdf: URDF file (the same one the engines load, possibly with a different declared mass
            of the held object).
        frame: name of the controlled frame (a link of the URDF), e.g. ``held_block``.
        joint_names: the engine's movable joints, in the engine's order; the model's joints are
            matched by name so arrays ``q`` (n,) mean the same thing on both sides.
    """

    def __init__(self, urdf: Path | str, frame: str, joint_names: list[str]):
        self.model = pin.buildModelFromUrdf(str(urdf))
        self.data = self.model.createData()
        if not self.model.existFrame(frame):
            raise ValueError(f"frame {frame!r} is not in {urdf}")
        self.frame_id = self.model.getFrameId(frame)
        model_joints = [self.model.names[i] for i in range(1, self.model.njoints)]
        if model_joints != list(joint_names):
            raise ValueError(
                f"joint order differs between the engine {list(joint_names)} and the pinocchio "
                f"model {model_joints}; both must load the same URDF")
        if self.model.nq != self.model.nv:
            raise ValueError("only revolute/prismatic joints are supported (nq == nv)")
        self.n = self.model.nv
        self._ref = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        self._lower = np.tril_indices(self.n, -1)

    def kinematics(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Forward kinematics of the controlled frame.

        Returns ``(p (3,), R (3, 3), J (6, n))``: world position and rotation of the frame, and
        its Jacobian [v; ω] = J q̇ expressed in the world-aligned frame at the frame's origin.
        """
        m, d = self.model, self.data
        pin.computeJointJacobians(m, d, q)  # also runs forward kinematics
        pin.updateFramePlacement(m, d, self.frame_id)
        oMf = d.oMf[self.frame_id]
        J = pin.getFrameJacobian(m, d, self.frame_id, self._ref)
        return oMf.translation, oMf.rotation, J

    def gravity(self, q: np.ndarray) -> np.ndarray:
        """Gravity torques g(q) (n,) N·m of the modelled masses."""
        return pin.computeGeneralizedGravity(self.model, self.data, q)

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """Joint-space inertia M(q) (n, n), symmetric."""
        M = pin.crba(self.model, self.data, q).copy()     # crba fills the upper triangle
        lower = self._lower
        M[lower] = M.T[lower]
        return M

    def frame_pose(self, q: np.ndarray) -> Pose:
        """World pose of the controlled frame at ``q``."""
        p, R, _ = self.kinematics(q)
        return Pose(p.copy(), matrix_to_quat(R))

    def inverse_kinematics(self, target: Pose, q0: np.ndarray, iters: int = 200,
                           tol: float = 1e-5, damping: float = 1e-4) -> np.ndarray:
        """Damped least-squares IK for the controlled frame (used to place the arm at reset).

        Raises ``RuntimeError`` if the pose error stays above ``tol`` (unreachable pose).
        """
        q = np.array(q0, dtype=float)
        lo, hi = self.model.lowerPositionLimit, self.model.upperPositionLimit
        R_t = quat_to_matrix(target.q)
        for _ in range(iters):
            p, R, J = self.kinematics(q)
            e = np.concatenate([target.p - p, pin.log3(R_t @ R.T)])
            if np.linalg.norm(e) < tol:
                return q
            dq = J.T @ np.linalg.solve(J @ J.T + damping * np.eye(6), e)
            q = np.clip(q + dq, lo, hi)
        raise RuntimeError(f"IK did not converge to {target} (residual {np.linalg.norm(e):.2e})")
