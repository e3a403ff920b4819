"""Residual composition on top of the object-centric ProMP: set-points, features, the policy.

Composition [C22]
-----------------
The residual policy outputs ``Δxₜ = [Δpₜ, Δωₜ]`` in the **target object's frame**: a translation
``Δp`` (m) and a rotation vector ``Δω`` (rad). The learner's action ``u ∈ [-1, 1]⁶`` (SAC's
tanh-squashed action) is mapped to it by a fixed per-component scale (``ResidualScale``)::

    Δp = s_p · u[0:3],    Δω = s_ω · u[3:6]      (default s_p = 2.5 cm, s_ω = 0.02 rad ≈ 1.1°)

and the set-point sent to the controller at policy step t is::

    p_des(t) = p_nom(t) + β(t) · Δpₜ
    q_des(t) = exp(β(t) · Δωₜ) ∘ q_nom(t)          (Hamilton product, wxyz; Δω is applied on the
                                                    left, i.e. about the target frame's axes)

with ``[p_nom(t), q_nom(t)]`` the ProMP's mean at phase (t + 1) / T, conditioned on the episode's
start pose (``NominalPolicy``), and ``β(t) ∈ {0, 1}`` a gate (``resbench.baselines.residual.
gates``). So β = 0 gives the nominal set-point exactly. The default s_p = 2.5 cm covers the
≈ 1 cm tracking error of the low-gain controller near the hole with room to over-command (a
low-gain impedance needs a set-point beyond the target to push against friction), while staying
far below the approach's scale (≈ 30 cm) so the residual cannot undo the primitive.
s_ω = 0.02 rad: the controller already tracks orientation within ≈ 0.5° (ProMP-only runs end at
0.2–0.4°), and a larger bound lets an imprecise residual tilt the block past the few degrees a
1 mm-a-side clearance tolerates — with s_ω = 0.1 rad, trained residuals ended 2–5° off and
jammed.
The residual-SAC methods bound the translation at s_p = 4 cm
(``SacConfig.residual_position_scale``, measured: more success on both engines than at 2.5 cm,
since SAC's exploration noise scales with the bound).

The training env over these set-points is ``resbench.baselines.residual.semi_mdp.ResidualEnv``
(one step per gated decision); ``residual_policy`` is the same composition as a ``Policy``.

Residual observation (``ResidualComposer.features``), (33,) float32
--------------------------------------------------------------------
``[p_tip / 0.1 m, q_tip, v_tip / 0.1 m/s, ω_tip, phase, p_nom(t) / 0.1 m, q_nom(t),
(p_tip − p_nom(t)) / 1 cm, log(q_nom(t)⁻¹ ∘ q_tip) / 0.1 rad, u_{t−1}]`` — the base env's
object-centric state, the nominal set-point of this step, the tip's error to it, and the residual
applied at the previous step (u ∈ [-1, 1]⁶, zero after a β = 0 step). Lengths are rescaled so the
features are of order one (an MLP learns poorly from centimetre errors written in metres).

Why u_{t−1}: the tracking error that the residual must cancel comes from friction and the
unmodelled load, and once it is cancelled the tip sits where it should — the state alone no
longer says how large the correction must stay. With the last correction in the observation the
problem is Markov again and a residual can act like an integral term (u_t = u_{t−1} − k e_t); a
memoryless proportional correction leaves millimetres of error, too much for a 1 mm clearance.
The gate is not a feature: at every decision β = 1 by construction.

Incremental residual (``SacConfig.residual_mode = "incremental"``)
------------------------------------------------------------------
The learner's action a_t ∈ [-1, 1]⁶ is a change of the residual: u_t = clip(u_{t−1} + r a_t,
±1), r = ``residual_increment``, and u_t (not a_t) sets the set-point and the next features'
u_{t−1} (reset to zero after a β = 0 step, as in the absolute mode). Holding a correction is the
zero action and a proportional map a_t = −k e_t is the integral term itself, the form of
``experiments/scripted_residual.py`` (u ← u − k e, 70–80 % on the variance gate). The semi-MDP is
the same: u_{t−1} is in the state.

Reference: [C22] J. Carvalho, D. Koert, M. Daniv, J. Peters, "Residual Robot Learning for
Object-Centric Probabilistic Movement Primitives", arXiv:2203.03918, 2022.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from resbench.baselines.priors.nominal import NominalPolicy
from resbench.baselines.priors.promp import ProMP
from resbench.baselines.residual.gates import Gate, GateInput
from resbench.tasks.geometry import quat_conj, quat_exp, quat_log, quat_mul, quat_normalize

#: Length of the residual observation (see the module docstring); 6 fewer without u_{t−1}.
FEATURE_DIM = 33
#: Feature units: absolute positions (m), velocities (m/s), position errors (m), rotation errors
#: (rad) are divided by these.
POS_UNIT, VEL_UNIT, ERR_UNIT, ROT_ERR_UNIT = 0.1, 0.1, 0.01, 0.1


@dataclass(frozen=True)
class ResidualScale:
    """Bounds of the residual: ``Δp = position · u[:3]`` (m), ``Δω = rotation · u[3:]`` (rad)
    for ``u ∈ [-1, 1]⁶``."""

    position: float = 0.025
    """Largest translation per axis, metres (2.5 cm)."""
    rotation: float = 0.02
    """Largest rotation-vector component, radians (≈ 1.1°)."""

    def __post_init__(self) -> None:
        for name in ("position", "rotation"):
            v = getattr(self, name)
            if not np.isfinite(v) or v < 0:
                raise ValueError(f"ResidualScale.{name} must be a finite number >= 0, got {v!r}")

    def delta(self, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(Δp, Δω)`` of a learner action ``u`` (6,) in [-1, 1] (values outside are clipped)."""
        u = np.asarray(u, dtype=float)
        if u.shape != (6,):
            raise ValueError(f"residual action must have shape (6,), got {u.shape}")
        if not np.all(np.isfinite(u)):
            raise ValueError(f"residual action contains NaN or inf: {u}")
        u = np.clip(u, -1.0, 1.0)
        return self.position * u[:3], self.rotation * u[3:]


def compose(nominal: np.ndarray, beta: int, dp: np.ndarray, dw: np.ndarray) -> np.ndarray:
    """Set-point (7,) ``[p_nom + β Δp, exp(β Δω) ∘ q_nom]`` (see the module docstring).

    β = 0 returns ``nominal`` unchanged (a copy), bit for bit."""
    nominal = np.asarray(nominal, dtype=float)
    if beta not in (0, 1):
        raise ValueError(f"gate value beta must be 0 or 1, got {beta!r}")
    if beta == 0:
        return nominal.copy()
    p = nominal[:3] + np.asarray(dp, dtype=float)
    q = quat_normalize(quat_mul(quat_exp(np.asarray(dw, dtype=float)), nominal[3:7]))
    return np.concatenate([p, q])


class ResidualComposer:
    """Nominal set-points, gate, features and composition for one episode at a time.

    Shared by ``ResidualEnv`` (training) and the evaluation policy (``residual_policy``), so the
    two apply exactly the same rule. Call ``begin(obs0)`` at each reset.
    """

    def __init__(self, promp: ProMP, gate: Gate, scale: ResidualScale, n_steps: int,
                 last_action_feature: bool = True, increment: float | None = None):
        if n_steps < 2:
            raise ValueError(f"n_steps must be >= 2, got {n_steps}")
        if increment is not None:
            if not (np.isfinite(increment) and 0 < increment <= 1):
                raise ValueError(f"increment must be in (0, 1], got {increment!r}")
            if not last_action_feature:
                raise ValueError("an incremental residual needs its accumulated correction "
                                 "u_{t-1} among the features (last_action_feature=True)")
        self.increment = increment
        self.nominal = NominalPolicy(promp, n_steps)
        self.gate = gate
        self.scale = scale
        self.n_steps = n_steps
        self.last_action_feature = last_action_feature
        self.feature_dim = FEATURE_DIM if last_action_feature else FEATURE_DIM - 6
        self._poses: np.ndarray | None = None

    def begin(self, obs0: np.ndarray) -> None:
        """Condition the ProMP on the episode's start pose (tabulates the T set-points)."""
        self._poses = self.nominal.reset(obs0)
        self.last_u = np.zeros(6)

    def nominal_action(self, step: int) -> np.ndarray:
        """(7,) nominal set-point ``[p_nom, q_nom]`` of policy step ``step`` (clamped to T − 1)."""
        if self._poses is None:
            raise RuntimeError("ResidualComposer.begin(obs0) must be called at each reset")
        return self._poses[min(step, self.n_steps - 1)]

    def beta(self, obs: np.ndarray, step: int) -> int:
        """Gate value β(t) for the action at ``step`` given the observation before it."""
        phase = min(step / (self.n_steps - 1), 1.0)
        return int(self.gate(GateInput(step=step, phase=phase, position=obs[:3])))

    def features(self, obs: np.ndarray, step: int) -> np.ndarray:
        """(33,) residual observation at ``step`` (see the module docstring)."""
        obs = np.asarray(obs, dtype=float)
        nom = self.nominal_action(step)
        rot_err = quat_log(quat_mul(quat_conj(nom[3:7]), obs[3:7]))
        f = np.concatenate([obs[:3] / POS_UNIT, obs[3:7], obs[7:10] / VEL_UNIT, obs[10:13],
                            obs[13:14], nom[:3] / POS_UNIT, nom[3:7],
                            (obs[:3] - nom[:3]) / ERR_UNIT, rot_err / ROT_ERR_UNIT,
                            self.last_u if self.last_action_feature else ()])
        return f.astype(np.float32)

    def action(self, step: int, beta: int, u: np.ndarray | None) -> np.ndarray:
        """Set-point of ``step``: the nominal composed with the residual ``u`` (ignored, and may
        be None, when β = 0). With an ``increment`` the learner's ``u`` is a change:
        the residual applied is ``clip(u_{t−1} + increment · clip(u, ±1), ±1)`` (module
        docstring, "Incremental residual")."""
        nom = self.nominal_action(step)
        if beta == 0:
            self.last_u = np.zeros(6)
            return compose(nom, 0, np.zeros(3), np.zeros(3))
        if u is None:
            raise ValueError(f"step {step} is gated (beta = 1) but no residual action was given")
        if self.increment is not None:
            self.scale.delta(u)                                     # shape and finiteness
            u = np.clip(self.last_u + self.increment * np.clip(np.asarray(u, dtype=float),
                                                               -1.0, 1.0), -1.0, 1.0)
        dp, dw = self.scale.delta(u)
        self.last_u = np.clip(np.asarray(u, dtype=float), -1.0, 1.0)
        return compose(nom, 1, dp, dw)


def residual_policy(composer: ResidualComposer, residual):
    """``policy(obs, step) -> (7,)`` set-point for ``rollout``: nominal + β · residual, with
    ``residual(features) -> u (6,)`` queried only at gated steps. Resets at step 0."""
    def policy(obs: np.ndarray, step: int) -> np.ndarray:
        if step == 0:
            composer.begin(obs)
        beta = composer.beta(obs, step)
        u = residual(composer.features(obs, step)) if beta else None
        return composer.action(step, beta, u)
    return policy
