"""Residual gates against hand-computed expectations."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.special import expit

from resbench.baselines.residual.gates import (
    GATES,
    AlwaysGate,
    DistanceGate,
    GateInput,
    NoGate,
    VarianceGate,
)
from resbench.baselines.priors.promp import ProMP, ProMPConfig


def inp(phase: float = 0.5, position=(0.0, 0.0, 0.0), step: int = 0) -> GateInput:
    return GateInput(step=step, phase=phase, position=np.array(position, dtype=float))


def test_constant_gates():
    for phase in (0.0, 0.5, 1.0):
        assert NoGate()(inp(phase)) == 0
        assert AlwaysGate()(inp(phase)) == 1
    assert set(GATES) == {"none", "always", "distance", "variance"}
    assert GATES["distance"] is DistanceGate


def test_distance_gate_hand_computed():
    gate = DistanceGate(radius=0.0625, goal=(0.5, 0.0, -0.25))
    # ‖p − goal‖ = 0.0625 exactly (powers of two): on the boundary the gate is open (≤).
    assert gate(inp(position=(0.5625, 0.0, -0.25))) == 1
    assert gate(inp(position=(0.5, 0.0, -0.25))) == 1
    # 3-4-5 triangle scaled by 0.02: distance 0.1 > 0.0625.
    assert gate(inp(position=(0.5 + 0.06, 0.08, -0.25))) == 0
    # Default: 5 cm around the origin.
    assert DistanceGate()(inp(position=(0.03, 0.0, 0.039))) == 1   # 4.92 cm
    assert DistanceGate()(inp(position=(0.03, 0.0, 0.041))) == 0   # 5.08 cm
    with pytest.raises(ValueError, match="radius"):
        DistanceGate(radius=-0.1)
    with pytest.raises(ValueError, match="goal must be 3"):
        DistanceGate(goal=(0.0, 0.0))


def test_variance_gate_table_hand_computed():
    # ε = 3 mm. Dim 1 is below ε at z = 0.5 and rises linearly to 0.05 at z = 1: it crosses ε at
    # z = 0.5 + 0.5 · (0.003 − 0.002) / (0.05 − 0.002) = 0.5104. Dim 0 falls from 0.004 (z = 0.5)
    # to 0.001 (z = 1): below ε from z = 0.5 + 0.5 · (0.004 − 0.003) / 0.003 = 0.6667.
    gate = VarianceGate(phases=np.array([0.0, 0.5, 1.0]),
                        sigma=np.array([[0.010, 0.020], [0.004, 0.002], [0.001, 0.050]]),
                        eps=0.003)
    expected = {0.0: 0, 0.25: 0, 0.5: 1, 0.505: 1, 0.52: 0, 0.6: 0, 0.66: 0, 0.67: 1, 1.0: 1}
    assert {z: gate(inp(z)) for z in expected} == expected
    np.testing.assert_allclose(gate.sigma_at(0.25), [0.007, 0.011])


def two_basis_promp() -> ProMP:
    """A ProMP whose position std is known in closed form.

    With n_basis = 2 (h = 1/2, centres −1 and 2) the normalised basis is
    φ(z) = [1 − s(z), s(z)] with s(z) = sigmoid(12 z − 6) (see test_promp). With a rank-one block
    Σ^{(dd)} = a aᵀ, σ_d(z) = |φ(z)ᵀ a|:
      x: a = [0.01, 0]     → σ_x(z) = 0.01 · sigmoid(6 − 12 z), falling from 1 cm to 0.025 mm;
      y, z: a = [0.02, 0.02] → σ = 2 cm everywhere;
      orientation: a = [1e-4, 1e-4] rad → σ_r = 1e-4 < ε, which must NOT open the gate.
    σ_x ≤ 0.003 ⇔ sigmoid(6 − 12 z) ≤ 0.3 ⇔ z ≥ (6 − ln(3/7)) / 12 ≈ 0.57061.
    """
    config = ProMPConfig(n_basis=2, cov_reg=0.0)
    blocks = [np.array([0.01, 0.0]), np.array([0.02, 0.02]), np.array([0.02, 0.02])]
    blocks += [np.array([1e-4, 1e-4])] * 3
    cov = np.zeros((12, 12))
    for d, a in enumerate(blocks):
        cov[2 * d:2 * d + 2, 2 * d:2 * d + 2] = np.outer(a, a)
    return ProMP(config=config, q_ref=np.array([1.0, 0, 0, 0]), mean_w=np.zeros(12), cov_w=cov)


def test_variance_gate_from_promp_crosses_eps_at_known_phase():
    promp = two_basis_promp()
    z_cross = (6 - np.log(3 / 7)) / 12
    gate = VarianceGate.from_promp(promp, n_steps=1001, eps=0.003)
    assert gate.sigma.shape == (1001, 3)  # position dims only
    np.testing.assert_allclose(gate.sigma[:, 0], 0.01 * expit(6 - 12 * gate.phases), rtol=1e-10)
    np.testing.assert_allclose(gate.sigma[:, 1:], 0.02, rtol=1e-10)
    assert gate(inp(z_cross - 0.002)) == 0
    assert gate(inp(z_cross + 0.002)) == 1
    assert gate(inp(0.0)) == 0 and gate(inp(1.0)) == 1
    # The orientation std (1e-4 rad) is below ε everywhere; had it been compared, β would be 1.
    assert np.all(promp.std(gate.phases)[:, 3:] < 0.003)


def test_gate_input_and_variance_gate_validation():
    with pytest.raises(ValueError, match="phase must lie in \\[0, 1\\]"):
        inp(phase=1.2)
    with pytest.raises(ValueError, match="position must be a finite \\(3,\\)"):
        inp(position=(0.0, 0.0))
    with pytest.raises(ValueError, match="step must be an int >= 0"):
        inp(step=-1)
    with pytest.raises(ValueError, match="strictly increasing"):
        VarianceGate(phases=np.array([0.0, 0.0]), sigma=np.ones((2, 3)))
    with pytest.raises(ValueError, match="shape \\(T=2, d\\)"):
        VarianceGate(phases=np.array([0.0, 1.0]), sigma=np.ones((3, 3)))
    with pytest.raises(ValueError, match="n_steps must be an int >= 2"):
        VarianceGate.from_promp(two_basis_promp(), n_steps=1)
