"""σ(s) (nearest demonstration wrist distance) and the uncertainty loss / reward terms against
hand computations."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from resbench.baselines.residual.uncertainty import DemoUncertainty, uncertainty_bonus, uncertainty_loss


def test_sigma_is_the_nearest_neighbour_distance_brute_force():
    rng = np.random.default_rng(0)
    pts = rng.normal(size=(500, 3)) * 0.1
    q = rng.normal(size=(200, 3)) * 0.15
    brute = np.sqrt(((q[:, None, :] - pts[None, :, :]) ** 2).sum(-1)).min(1)
    sigma = DemoUncertainty(pts)
    np.testing.assert_allclose(sigma(q), brute, rtol=0, atol=1e-12)
    assert sigma(pts[17]) == 0.0                     # on a demonstration point: 0
    assert isinstance(sigma(q[0]), float) and sigma(q[0]) == pytest.approx(brute[0])


def test_sigma_by_hand_and_bad_inputs():
    sigma = DemoUncertainty(np.array([[0.0, 0, 0], [1.0, 0, 0]]))
    np.testing.assert_allclose(sigma(np.array([[0.3, 0.4, 0.0], [1.0, 0.0, 2.0]])), [0.5, 2.0])
    for bad in (np.zeros((0, 3)), np.zeros((4, 2)), np.array([[np.nan, 0, 0]])):
        with pytest.raises(ValueError):
            DemoUncertainty(bad)


def test_loss_value_and_gradient_by_hand():
    # B = 2: m_0 = (3, 4) (‖m_0‖ = 5), σ_0 = 0.1; m_1 = (0, −1) (‖m_1‖ = 1), σ_1 = 0.4
    m = torch.tensor([[3.0, 4.0], [0.0, -1.0]], dtype=torch.float64, requires_grad=True)
    sigma = torch.tensor([[0.1], [0.4]], dtype=torch.float64)
    loss = uncertainty_loss(sigma, m)
    # L = −(0.1·5 + 0.4·1) / 2 = −0.45
    assert loss.item() == pytest.approx(-0.45, abs=1e-15)
    loss.backward()
    # ∂L/∂m_b = −σ_b m_b / (B ‖m_b‖): row 0: −0.1·(3, 4)/(2·5) = (−0.03, −0.04);
    # row 1: −0.4·(0, −1)/(2·1) = (0, 0.2)
    np.testing.assert_allclose(m.grad.numpy(), [[-0.03, -0.04], [0.0, 0.2]], atol=1e-15)


def test_loss_gradient_is_zero_at_a_zero_residual_and_checks_shapes():
    m = torch.zeros(3, 4, requires_grad=True)
    uncertainty_loss(torch.ones(3), m).backward()
    assert torch.equal(m.grad, torch.zeros(3, 4))
    with pytest.raises(ValueError):
        uncertainty_loss(torch.ones(2), torch.ones(3, 4))


def test_reward_bonus_by_hand():
    b = uncertainty_bonus(np.array([0.1, 0.0, 2.0]), np.array([[3.0, 4.0], [9.0, 9.0],
                                                              [0.0, -0.5]]))
    np.testing.assert_allclose(b, [0.5, 0.0, 1.0])
