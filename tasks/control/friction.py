"""The plant's joint friction: physics, applied by the robot on every engine alike, never known
to the controller.

``τ_f = −b q̇ − f_c tanh(q̇ / v_s)`` (:class:`JointFriction`), integrated *linearly
implicitly* in q̇ per joint (:class:`PlantJointFriction`). Near rest the Coulomb term is a damping
``f_c / v_s`` (20 N·m·s/rad with the defaults); on the wrist joints' small inertia
``dt · f_c / v_s · (M⁻¹)ⱼⱼ`` exceeds 2 at 1 kHz, and the explicit law then reverses the joint's
velocity at every step: a two-step limit cycle at ±0.0175 rad/s on joint 7 on both engines,
which every observation read at the same phase as a constant false velocity (measured,
``results/README.md``). The linearly implicit torque is the one a backward-Euler step of the
joint under friction alone would apply, linearised at the current q̇::

    τ_f = −(b q̇ + f_c tanh(u)) / (1 + a (b + (f_c / v_s)(1 − tanh²(u)))),  u = q̇ / v_s,
    a   = dt · (M⁻¹)ⱼⱼ   (the joint's velocity response to its own torque over one step)

so friction alone can slow a joint to rest but never reverse it within one step; away from rest
(``a c ≪ 1``) it is the explicit law. ``M`` is the **plant's** joint-space inertia (the URDF with
the held block's real mass), refreshed at the policy rate with the controller's damping
(``resbench.tasks.robots.panda.PandaRobot``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from resbench.tasks.control.kernels import add_friction, friction_size


@dataclass(frozen=True)
class JointFriction:
    """Friction of the plant's joints, applied by the robot on every engine alike, never
    modelled by the controller: τ_f = −b q̇ − f_c tanh(q̇ / v_s), integrated linearly implicitly
    in q̇ (:class:`PlantJointFriction`).

    Values are of the order identified for the Panda (Gaz et al., "Dynamic Identification of the
    Franka Emika Panda Robot", RA-L 2019, report Coulomb terms of ≈ 0.2–0.7 N·m per joint).
    """

    viscous: tuple[float, ...] = (0.1, 0.1, 0.1, 0.1, 0.05, 0.05, 0.05)
    """b, N·m·s/rad, per joint."""
    coulomb: tuple[float, ...] = (0.5, 0.5, 0.5, 0.5, 0.2, 0.2, 0.2)
    """f_c, N·m, per joint."""
    stribeck_velocity: float = 0.01
    """v_s, rad/s: smoothing of the Coulomb term around zero velocity."""

    def __post_init__(self) -> None:
        for name in ("viscous", "coulomb"):
            v = getattr(self, name)
            if len(v) != 7 or any(not x >= 0 for x in v):
                raise ValueError(f"joint_friction.{name} = {list(v)!r} must list 7 numbers >= 0 "
                                 f"(one per Panda joint)")
        if not self.stribeck_velocity > 0:
            raise ValueError(f"joint_friction.stribeck_velocity = {self.stribeck_velocity!r} "
                             f"must be > 0")


class PlantJointFriction:
    """The plant's joint friction, linearly implicit in q̇ (module docstring)."""

    def __init__(self, friction: JointFriction, dt: float):
        n = len(friction.viscous)
        self.packed = np.zeros(friction_size(n))
        """[b, f_c, c₁, c₂, 1 / v_s] (``kernels.impedance_friction_torque``); ``b``, ``fc``,
        ``_c1`` and ``_c2`` are views of it, so ``refresh`` updates it in place."""
        self.b, self.fc = self.packed[0:n], self.packed[n:2 * n]
        self._c1, self._c2 = self.packed[2 * n:3 * n], self.packed[3 * n:4 * n]
        self.b[:], self.fc[:] = friction.viscous, friction.coulomb
        self.inv_vs = self.packed[4 * n] = 1.0 / friction.stribeck_velocity
        self.dt = float(dt)
        self.refresh(np.zeros(n))

    def refresh(self, minv_diag: np.ndarray) -> None:
        """Take the plant's ``(M⁻¹)ⱼⱼ`` (n,) at the current configuration."""
        a = self.dt * np.asarray(minv_diag, dtype=float)
        alpha = self.fc * self.inv_vs
        self._c1[:] = 1.0 + a * (self.b + alpha)      # denominator = c₁ − c₂ tanh²(u)
        self._c2[:] = a * alpha

    def add_to(self, tau: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """``tau += τ_f(q̇)`` in place (compiled, ``kernels.add_friction``); returns ``tau``."""
        add_friction(tau, qd, self.b, self.fc, self.inv_vs, self._c1, self._c2)
        return tau

    def torque(self, qd: np.ndarray) -> np.ndarray:
        """τ_f(q̇) (n,) alone."""
        return self.add_to(np.zeros_like(self.b), np.asarray(qd, dtype=float))
