"""Residual gates: when the learned residual is added to the ProMP's action.

The residual policy's action is composed as ``a = a_ProMP + β · a_residual`` with a gate
``β ∈ {0, 1}`` evaluated once per action step [C22]. Each gate is a small frozen
dataclass with ``__call__(inp: GateInput) -> int``; its rule is in its docstring.

The methods' gates (``make_gate``)
----------------------------------
``make_gate`` builds the four gates of the benchmark's methods; the gate is evaluated before
action t with ``GateInput(step=t, phase=min(t / (T − 1), 1), position=p_tip(t))`` where
``p_tip`` is the observed tip (held block) position in the target frame:

- ``none``: β = 0 (the ProMP alone);
- ``always``: β = 1;
- ``distance``: β = 1 iff ‖p_tip − 0‖ ≤ r, r = 5 cm around the hole's mouth (the target frame's
  origin): the last ≈ 5 cm of the approach plus the insertion, where the ≈ 1 cm error matters;
- ``variance``: β = 1 iff ∃ i ∈ {x, y, z}: σᵢ(phase) ≤ ε, ε = 3 mm, with σ the ProMP's
  demonstration std of the position (``VarianceGate.from_promp``). On ``block-insertion`` this
  is the second half of the episode (t ≥ 60 of 120), where the demonstrations converge on the
  hole.

Reference: [C22] J. Carvalho, D. Koert, M. Daniv, J. Peters, "Residual Robot Learning for
Object-Centric Probabilistic Movement Primitives", arXiv:2203.03918, 2022 (distance gate and
variance gate).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, Protocol

import numpy as np

from resbench.baselines.priors.promp import N_POS, ProMP

GateName = Literal["none", "always", "distance", "variance"]


@dataclass(frozen=True, eq=False)
class GateInput:
    """What a gate may look at, at one action step."""

    step: int
    """Index of the action in the episode (0-based)."""

    phase: float
    """ProMP phase z ∈ [0, 1] of this action (the caller clips ``step / (n_steps - 1)``)."""

    position: np.ndarray
    """(3,) position of the held object in the target object's frame, metres."""

    def __post_init__(self) -> None:
        is_int = isinstance(self.step, (int, np.integer)) and not isinstance(self.step, bool)
        if not is_int or self.step < 0:
            raise ValueError(f"GateInput.step must be an int >= 0, got {self.step!r}")
        phase = float(self.phase)
        if not 0.0 <= phase <= 1.0:
            raise ValueError(f"GateInput.phase must lie in [0, 1], got {self.phase!r}; clip the "
                             "phase at the end of the primitive")
        p = np.array(self.position, dtype=float)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise ValueError(f"GateInput.position must be a finite (3,) array in metres, got "
                             f"{np.shape(self.position)} {self.position!r}")
        p.setflags(write=False)
        object.__setattr__(self, "step", int(self.step))
        object.__setattr__(self, "phase", phase)
        object.__setattr__(self, "position", p)


class Gate(Protocol):
    """A residual gate: ``β = gate(inp) ∈ {0, 1}``."""

    def __call__(self, inp: GateInput) -> int: ...


@dataclass(frozen=True)
class NoGate:
    """β = 0 always: the ProMP alone (the ``promp`` baseline, no residual)."""

    def __call__(self, inp: GateInput) -> int:
        return 0


@dataclass(frozen=True)
class AlwaysGate:
    """β = 1 always: the residual acts at every step (``residual-always``)."""

    def __call__(self, inp: GateInput) -> int:
        return 1


@dataclass(frozen=True)
class DistanceGate:
    """β = 1 iff ``‖p − goal‖₂ ≤ radius`` [C22]: the residual acts only near the goal,
    where precision matters; far away the ProMP alone moves the object."""

    radius: float = 0.05
    """Gate radius, metres."""

    goal: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """Goal (e.g. the hole) position in the target object's frame, metres."""

    def __post_init__(self) -> None:
        if not np.isfinite(self.radius) or self.radius < 0:
            raise ValueError(f"DistanceGate.radius must be a finite distance >= 0 m, got "
                             f"{self.radius!r}")
        goal = tuple(float(g) for g in np.asarray(self.goal, dtype=float).reshape(-1))
        if len(goal) != 3 or not all(np.isfinite(goal)):
            raise ValueError(f"DistanceGate.goal must be 3 finite coordinates in metres, got "
                             f"{self.goal!r}")
        object.__setattr__(self, "goal", goal)

    def __call__(self, inp: GateInput) -> int:
        return int(np.linalg.norm(inp.position - np.asarray(self.goal)) <= self.radius)


@dataclass(frozen=True, eq=False)
class VarianceGate:
    """β(z) = 1 iff ∃ i: σ_i(z) ≤ ε [C22]: the residual acts where the demonstrations
    agree (low variance means the task constrains the motion there, e.g. insertion), and leaves
    the ProMP alone where the demonstrations vary freely.

    ``σ`` is tabulated at ``phases`` and linearly interpolated at ``inp.phase`` (clamped to the
    table's ends). ``from_promp`` tabulates the ProMP's demonstration std of the **position**
    dimensions only: ε is a length (metres), while the rotation-vector dimensions are in radians,
    so ``σ_r ≤ ε`` would compare unlike units (0.003 rad ≈ 0.17° is an unrelated, much stricter
    criterion) and an orientation gate would need its own threshold in radians.
    """

    phases: np.ndarray
    """(T,) strictly increasing phases at which ``sigma`` is tabulated."""

    sigma: np.ndarray
    """(T, d) standard deviations σ_i(z), same unit as ``eps`` (metres for ``from_promp``)."""

    eps: float = 0.003
    """Threshold ε, in the unit of ``sigma`` (metres: 3 mm by default)."""

    def __post_init__(self) -> None:
        phases = np.array(self.phases, dtype=float)
        sigma = np.array(self.sigma, dtype=float)
        if phases.ndim != 1 or len(phases) < 1:
            raise ValueError(f"VarianceGate.phases must be a 1-D array (T,), got shape "
                             f"{phases.shape}")
        if sigma.ndim == 1:
            sigma = sigma[:, None]
        if sigma.ndim != 2 or sigma.shape[0] != len(phases):
            raise ValueError(f"VarianceGate.sigma must have shape (T={len(phases)}, d), got "
                             f"{np.shape(self.sigma)}")
        if not (np.all(np.isfinite(phases)) and np.all(np.isfinite(sigma))) or np.any(sigma < 0):
            raise ValueError("VarianceGate.phases/sigma must be finite and sigma >= 0")
        if np.any(np.diff(phases) <= 0):
            raise ValueError("VarianceGate.phases must be strictly increasing")
        if not np.isfinite(self.eps) or self.eps <= 0:
            raise ValueError(f"VarianceGate.eps must be a finite threshold > 0, got {self.eps!r}")
        for a in (phases, sigma):
            a.setflags(write=False)
        object.__setattr__(self, "phases", phases)
        object.__setattr__(self, "sigma", sigma)
        object.__setattr__(self, "eps", float(self.eps))

    @staticmethod
    def from_promp(promp: ProMP, n_steps: int, eps: float = 0.003) -> "VarianceGate":
        """Tabulate ``promp.std`` of the position dims at ``linspace(0, 1, n_steps)`` (one entry
        per action step of an ``n_steps``-action primitive)."""
        if isinstance(n_steps, bool) or not isinstance(n_steps, (int, np.integer)) or n_steps < 2:
            raise ValueError(f"VarianceGate.from_promp: n_steps must be an int >= 2, got "
                             f"{n_steps!r}")
        phases = np.linspace(0.0, 1.0, int(n_steps))
        return VarianceGate(phases=phases, sigma=promp.std(phases)[:, :N_POS], eps=eps)

    def sigma_at(self, phase: float) -> np.ndarray:
        """(d,) σ linearly interpolated at ``phase``."""
        return np.array([np.interp(phase, self.phases, s) for s in self.sigma.T])

    def __call__(self, inp: GateInput) -> int:
        return int(np.any(self.sigma_at(inp.phase) <= self.eps))


#: Gate classes by the name used in method configurations (e.g. ``residual-variance-gate``).
#: Constructor arguments differ per class; build gates with explicit arguments.
GATES: dict[str, type] = {
    "none": NoGate,
    "always": AlwaysGate,
    "distance": DistanceGate,
    "variance": VarianceGate,
}


def make_gate(name: GateName, promp: ProMP, n_steps: int, radius: float = 0.05,
              eps: float = 0.003) -> Gate:
    """The gate of a method by name: ``none``, ``always``, ``distance`` (``radius`` m around the
    hole's mouth) or ``variance`` (``eps`` m on the ProMP's position std)."""
    builders = {
        "none": lambda: NoGate(),
        "always": lambda: AlwaysGate(),
        "distance": lambda: DistanceGate(radius=radius, goal=(0.0, 0.0, 0.0)),
        "variance": lambda: VarianceGate.from_promp(promp, n_steps, eps),
    }
    if name not in builders:
        raise ValueError(f"unknown gate {name!r}; expected one of {', '.join(builders)}")
    return builders[name]()
