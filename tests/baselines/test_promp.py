"""Tests of the object-centric ProMP against closed forms and seeded statistics."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.special import expit

from resbench.baselines.priors.promp import (
    N_DIMS,
    ProMP,
    ProMPConfig,
    basis,
    poses_to_vectors,
    quaternion_mean,
    vectors_to_poses,
)
from resbench.tasks.geometry import quat_angle, quat_exp, quat_mul, quat_normalize


def random_unit_quat(rng: np.random.Generator) -> np.ndarray:
    return quat_normalize(rng.standard_normal(4))


def random_promp(rng: np.random.Generator, n_basis: int = 5, **cfg) -> ProMP:
    """A ProMP with a random, well-conditioned weight covariance."""
    config = ProMPConfig(n_basis=n_basis, **cfg)
    nw = N_DIMS * n_basis
    a = rng.standard_normal((nw, nw))
    cov = a @ a.T / nw + 0.1 * np.eye(nw)
    return ProMP(config=config, q_ref=random_unit_quat(rng), mean_w=rng.standard_normal(nw),
                 cov_w=cov)


def synthetic_pose_demos(rng: np.random.Generator, n_demos: int = 12) -> list[np.ndarray]:
    """Smooth approach-and-turn pose demonstrations of different lengths with variability."""
    q0 = quat_normalize(np.array([0.9, 0.1, -0.3, 0.2]))
    demos = []
    for _ in range(n_demos):
        t = np.linspace(0, 1, int(rng.integers(40, 90)))
        start = np.array([0.3, -0.1, 0.2]) + 0.03 * rng.standard_normal(3)
        p = start[None, :] * (1 - t[:, None]) ** 2
        axis = np.array([0.0, 0.0, 1.0]) + 0.1 * rng.standard_normal(3)
        angle = (0.6 + 0.1 * rng.standard_normal()) * (1 - t)
        q = np.array([quat_mul(q0, quat_exp(a * axis / np.linalg.norm(axis))) for a in angle])
        demos.append(np.concatenate([p, q], axis=1))
    return demos


# ----------------------------------------------------------------------------- basis & config
def test_basis_two_functions_hand_computed():
    # n=2, width_scale=1 -> h = 1/2, centres -2h = -1 and 1+2h = 2. Normalised:
    # φ1 = 1 / (1 + exp(((z-2)² - (z+1)²) / (2h²))) = sigmoid(3 (2z - 1) / 0.5) = sigmoid(12 z - 6).
    config = ProMPConfig(n_basis=2)
    assert config.width == 0.5
    np.testing.assert_allclose(config.centres, [-1.0, 2.0])
    z = np.linspace(0, 1, 11)
    phi = basis(z, config)
    np.testing.assert_allclose(phi[:, 1], expit(12 * z - 6), rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(phi.sum(axis=1), 1.0, rtol=1e-14)


def test_config_rejects_bad_values_and_unknown_keys():
    with pytest.raises(ValueError, match="n_basis must be >= 2"):
        ProMPConfig(n_basis=1)
    with pytest.raises(ValueError, match="ridge must be >= 0"):
        ProMPConfig(ridge=-1.0)
    with pytest.raises(ValueError, match="unknown ProMPConfig keys \\['n_basiss'\\]"):
        ProMPConfig.from_dict({"n_basiss": 10})
    c = ProMPConfig(n_basis=7, ridge=1e-3)
    assert ProMPConfig.from_dict(json.loads(json.dumps(c.to_dict()))) == c


# ----------------------------------------------------------------------------- conditioning
@pytest.mark.parametrize("full_cov", [False, True])
def test_condition_equals_joint_gaussian_conditional(full_cov):
    rng = np.random.default_rng(0)
    promp = random_promp(rng, n_basis=5, obs_noise=0.05)
    phase = 0.37
    y_star = rng.standard_normal(6)
    if full_cov:
        b = rng.standard_normal((6, 6))
        sigma_y = 0.1 * b @ b.T + 0.01 * np.eye(6)
    else:
        sigma_y = 0.05**2 * np.eye(6)
    cond = promp.condition(phase, y_star, sigma_y if full_cov else None)

    # Independent construction: y = Ψᵀ w + ε, ε ~ N(0, Σ_y). Joint of (w, y):
    #   mean [μ; Ψᵀμ],  cov [[Σ, ΣΨ], [ΨᵀΣ, ΨᵀΣΨ + Σ_y]]
    # Textbook conditional: μ_{w|y} = μ_w + Σ_wy Σ_yy⁻¹ (y − μ_y),
    #                       Σ_{w|y} = Σ_ww − Σ_wy Σ_yy⁻¹ Σ_yw.
    phi = basis(np.array([phase]), promp.config)[0]
    psi = np.zeros((promp.n_weights, 6))
    n = promp.config.n_basis
    for d in range(6):
        psi[d * n:(d + 1) * n, d] = phi
    mu, sig = promp.mean_w, promp.cov_w
    joint_mean = np.concatenate([mu, psi.T @ mu])
    joint_cov = np.block([[sig, sig @ psi], [psi.T @ sig, psi.T @ sig @ psi + sigma_y]])
    nw = promp.n_weights
    s_ww, s_wy, s_yy = joint_cov[:nw, :nw], joint_cov[:nw, nw:], joint_cov[nw:, nw:]
    gain = s_wy @ np.linalg.inv(s_yy)
    mu_expected = joint_mean[:nw] + gain @ (y_star - joint_mean[nw:])
    cov_expected = s_ww - gain @ s_wy.T

    np.testing.assert_allclose(cond.mean_w, mu_expected, atol=1e-8, rtol=0)
    np.testing.assert_allclose(cond.cov_w, cov_expected, atol=1e-8, rtol=0)
    # The conditioned object keeps the chart and config; its std shrinks at the via-point.
    assert cond.config == promp.config
    np.testing.assert_array_equal(cond.q_ref, promp.q_ref)
    assert np.all(cond.std([phase]) < promp.std([phase]))


def test_condition_passes_through_via_point_with_vanishing_noise():
    rng = np.random.default_rng(1)
    promp = ProMP.fit(synthetic_pose_demos(rng), ProMPConfig(n_basis=10, obs_noise=1e-9))
    phase = 0.6
    y_star = promp.mean([phase])[0] + np.array([0.02, -0.01, 0.015, 0.05, -0.04, 0.03])
    cond = promp.condition(phase, y_star)
    np.testing.assert_allclose(cond.mean([phase])[0], y_star, atol=1e-7)
    assert np.all(cond.std([phase])[0] < 1e-6)
    # Away from the via-point the conditioned std stays positive.
    assert np.all(cond.std([0.0])[0] > 1e-4)

    # A (7,) pose is accepted and mapped through the chart: the mean pose passes through it.
    target = promp.mean_poses([0.3])[0]
    target[:3] += [0.01, 0.0, -0.02]
    target[3:] = quat_mul(target[3:], quat_exp(np.array([0.0, 0.1, 0.0])))
    cond_pose = promp.condition(0.3, target)
    got = cond_pose.mean_poses([0.3])[0]
    np.testing.assert_allclose(got[:3], target[:3], atol=1e-7)
    assert quat_angle(got[3:], target[3:]) < 1e-6


def test_condition_rejects_bad_observation():
    promp = random_promp(np.random.default_rng(2))
    with pytest.raises(ValueError, match="y_obs must be a \\(6,\\)"):
        promp.condition(0.5, np.zeros(5))
    with pytest.raises(ValueError, match="obs_cov must be a finite \\(6, 6\\)"):
        promp.condition(0.5, np.zeros(6), np.eye(3))
    with pytest.raises(ValueError, match="NaN"):
        promp.condition(0.5, np.full(6, np.nan))


# ----------------------------------------------------------------------------- fitting
def test_fit_recovers_known_weight_distribution():
    # Draw N = 2000 weight vectors from a known N(μ_w, Σ_w), render noise-free trajectories of
    # random lengths on the same smooth basis, fit, and compare with the truth within 5 standard
    # errors: se(μ_i) = sqrt(Σ_ii / N), se(Σ_ij) = sqrt((Σ_ii Σ_jj + Σ_ij²) / N).
    rng = np.random.default_rng(3)
    config = ProMPConfig(n_basis=6, ridge=1e-10, cov_reg=0.0)
    nw = N_DIMS * config.n_basis
    a = 0.3 * rng.standard_normal((nw, nw))
    cov_true = a @ a.T / nw + 0.01 * np.eye(nw)
    mean_true = rng.standard_normal(nw)
    n_demos = 2000
    ws = rng.multivariate_normal(mean_true, cov_true, size=n_demos)
    ys = []
    for w in ws:
        phi = basis(np.linspace(0, 1, int(rng.integers(30, 80))), config)
        ys.append(phi @ w.reshape(N_DIMS, -1).T)
    promp = ProMP.fit_vectors(ys, np.array([1.0, 0, 0, 0]), config)

    se_mean = np.sqrt(np.diag(cov_true) / n_demos)
    d = np.diag(cov_true)
    se_cov = np.sqrt((np.outer(d, d) + cov_true**2) / n_demos)
    assert np.max(np.abs(promp.mean_w - mean_true) / se_mean) < 5.0
    assert np.max(np.abs(promp.cov_w - cov_true) / se_cov) < 5.0


def test_fit_poses_reference_and_mean_track_the_demos():
    rng = np.random.default_rng(4)
    demos = synthetic_pose_demos(rng, n_demos=30)
    promp = ProMP.fit(demos, ProMPConfig(n_basis=12))
    # q_ref is the Markley mean of every sample: it lies between the start (q0 ∘ exp(0.6 z))
    # and the end (q0) orientation of the demos.
    q0 = quat_normalize(np.array([0.9, 0.1, -0.3, 0.2]))
    assert 0.1 < quat_angle(promp.q_ref, q0) < 0.5
    # Mean pose at the end: p → 0, q → q0 (every demo ends there exactly).
    end = promp.mean_poses([1.0])[0]
    np.testing.assert_allclose(end[:3], 0.0, atol=1e-3)
    assert quat_angle(end[3:], q0) < 1e-2
    np.testing.assert_allclose(np.linalg.norm(promp.mean_poses(np.linspace(0, 1, 7))[:, 3:],
                                              axis=1), 1.0, rtol=1e-12)


def test_std_matches_monte_carlo_samples():
    rng = np.random.default_rng(5)
    promp = random_promp(rng, n_basis=4)
    phases = np.linspace(0, 1, 9)
    draws = np.stack([promp.sample(rng, phases) for _ in range(4000)])
    # Relative standard error of a sample std ≈ 1/sqrt(2N) ≈ 1.1 %; 6 % is > 5 se.
    np.testing.assert_allclose(draws.std(axis=0), promp.std(phases), rtol=0.06)
    np.testing.assert_allclose(draws.mean(axis=0), promp.mean(phases),
                               atol=6 * promp.std(phases).max() / np.sqrt(4000))
    with pytest.raises(ValueError, match="numpy.random.Generator"):
        promp.sample(42, phases)


# ----------------------------------------------------------------------------- orientation chart
def test_orientation_round_trip_within_60_degrees():
    rng = np.random.default_rng(6)
    q_ref = random_unit_quat(rng)
    axes = rng.standard_normal((500, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    angles = rng.uniform(0, np.deg2rad(60), size=500)
    r = axes * angles[:, None]
    y = np.concatenate([rng.standard_normal((500, 3)), r], axis=1)
    poses = vectors_to_poses(y, q_ref)
    for k in (0, 17, 250):  # the quaternion is q_ref ∘ exp(r)
        assert quat_angle(poses[k, 3:], quat_mul(q_ref, quat_exp(r[k]))) < 1e-7
    # Flip some signs: q and -q are the same rotation and must map to the same r.
    poses[::3, 3:] *= -1
    np.testing.assert_allclose(poses_to_vectors(poses, q_ref), y, atol=1e-10)


def test_quaternion_mean_is_sign_invariant_and_symmetric():
    rng = np.random.default_rng(7)
    q0 = random_unit_quat(rng)
    # Pairs q0 ∘ exp(±r) average to q0 exactly (local M = 2 diag(cos², sin² e eᵀ)), whatever
    # the signs of the individual quaternions.
    qs = []
    for _ in range(20):
        r = 0.5 * rng.standard_normal(3)
        for s in (1, -1):
            qs.append(quat_mul(q0, quat_exp(s * r)) * rng.choice([-1.0, 1.0]))
    assert quat_angle(quaternion_mean(np.array(qs)), q0) < 1e-7


# ----------------------------------------------------------------------------- save / load
def test_save_load_round_trip_is_exact(tmp_path):
    rng = np.random.default_rng(8)
    promp = ProMP.fit(synthetic_pose_demos(rng), ProMPConfig(n_basis=9, ridge=1e-4, obs_noise=1e-3))
    promp = promp.condition(0.5, promp.mean([0.5])[0] + 0.01)
    path = promp.save(tmp_path / "sub" / "promp.npz")
    loaded = ProMP.load(path)
    assert loaded.config == promp.config
    for name in ("q_ref", "mean_w", "cov_w"):
        np.testing.assert_array_equal(getattr(loaded, name), getattr(promp, name))
    # Only numeric / unicode arrays inside: loads with allow_pickle=False.
    with np.load(path, allow_pickle=False) as data:
        assert all(data[k].dtype != object for k in data.files)
    assert list(tmp_path.joinpath("sub").iterdir()) == [path]  # no temp file left behind


def test_load_rejects_unknown_config_keys_and_bad_suffix(tmp_path):
    promp = random_promp(np.random.default_rng(9))
    path = promp.save(tmp_path / "p.npz")
    with np.load(path) as data:
        arrays = {k: data[k] for k in data.files}
    cfg = json.loads(str(arrays["config_json"]))
    cfg["typo"] = 1
    arrays["config_json"] = np.array(json.dumps(cfg))
    np.savez(tmp_path / "bad.npz", **arrays)
    with pytest.raises(ValueError, match="unknown ProMPConfig keys \\['typo'\\]"):
        ProMP.load(tmp_path / "bad.npz")
    with pytest.raises(ValueError, match="must end in .npz"):
        promp.save(tmp_path / "p.pkl")


# ----------------------------------------------------------------------------- bad input
def test_fit_rejects_bad_demonstrations():
    rng = np.random.default_rng(10)
    good = synthetic_pose_demos(rng, n_demos=3)
    with pytest.raises(ValueError, match="demonstration 1 has shape \\(\\d+, 6\\), expected"):
        ProMP.fit([good[0], good[1][:, :6]])
    with pytest.raises(ValueError, match="at least 2 demonstrations"):
        ProMP.fit([good[0]])
    with pytest.raises(ValueError, match="single 2-D array"):
        ProMP.fit(good[0])
    bad = good[2].copy()
    bad[5, 1] = np.nan
    with pytest.raises(ValueError, match="demonstration 2 contains NaN/inf \\(first at row 5, "
                                         "column 1\\)"):
        ProMP.fit([good[0], good[1], bad])
    with pytest.raises(ValueError, match="at least 2 to define a phase"):
        ProMP.fit([good[0], good[1][:1]])
    zero_q = good[1].copy()
    zero_q[3, 3:] = 0.0
    with pytest.raises(ValueError, match="zero quaternion at row 3"):
        ProMP.fit([good[0], zero_q])
