"""Residual composition and the semi-MDP wrapper, on hand computations and a tiny fake env.

``FakeInsertionEnv`` / ``fake_demos`` / ``fake_context`` are reused by ``test_sac.py``.
"""

from __future__ import annotations

from dataclasses import dataclass

import gymnasium as gym
import numpy as np
import pytest

from resbench.baselines.base import RunContext, rollout
from resbench.baselines.priors.promp import ProMP, ProMPConfig
from resbench.baselines.residual.gates import (
    AlwaysGate, DistanceGate, GateInput, NoGate, VarianceGate, make_gate)
from resbench.baselines.residual.promp_composition import (
    FEATURE_DIM, ResidualComposer, ResidualScale, compose, residual_policy)
from resbench.baselines.residual.semi_mdp import ResidualEnv
from resbench.tasks.geometry import quat_angle, yaw_quat
from resbench.protocol import Protocol

GOAL = np.array([0.0, 0.0, -0.04])
BIAS = np.array([-0.010, 0.008, 0.0])
"""The fake plant's tracking error: it settles at set-point + BIAS (like the real task's
unmodelled mass and friction)."""


class FakeInsertionEnv(gym.Env):
    """A first-order 'tip' with the real task's obs/action layout, no physics.

    ``p ← p + 0.6 (p_des + BIAS − p)``, ``q ← q_des``; obs ``[p, q, v, ω=0, phase]``; reward
    ``1 − tanh(d / 0.02)`` (or the 1-based step number with ``step_reward``); success when the
    tip is within 3 mm of ``GOAL``. Records every action it receives.
    """

    def __init__(self, n_steps: int = 20, step_reward: bool = False):
        self.n_steps = n_steps
        self.step_reward = step_reward
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (14,), np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (7,), np.float32)
        self.actions: list[np.ndarray] = []
        self.resets = 0

    def _obs(self, v: np.ndarray) -> np.ndarray:
        return np.concatenate([self.p, self.q, v, np.zeros(3),
                               [self.t / self.n_steps]]).astype(np.float32)

    def _info(self) -> dict:
        d = float(np.linalg.norm(self.p - GOAL))
        return {"success": d < 0.003, "fail": False, "pos_error_mm": 1e3 * d,
                "ori_error_deg": float(np.rad2deg(quat_angle(self.q, np.array([1.0, 0, 0, 0]))))}

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        self.p = np.array([self.np_random.uniform(-0.1, 0.1), self.np_random.uniform(-0.1, 0.1),
                           self.np_random.uniform(0.15, 0.25)])
        self.q = np.array([1.0, 0.0, 0.0, 0.0])
        self.actions = []
        self.resets += 1
        return self._obs(np.zeros(3)), self._info()

    def step(self, action):
        action = np.asarray(action, dtype=float)
        assert action.shape == (7,)
        self.actions.append(action.copy())
        p_old = self.p
        self.p = self.p + 0.6 * (action[:3] + BIAS - self.p)
        self.q = action[3:7] / np.linalg.norm(action[3:7])
        self.t += 1
        info = self._info()
        d = np.linalg.norm(self.p - GOAL)
        reward = float(self.t) if self.step_reward else float(1.0 - np.tanh(d / 0.02))
        return self._obs((self.p - p_old) * 10.0), reward, False, self.t >= self.n_steps, info


def fake_demos(n: int, seed: int, n_steps: int = 20) -> np.ndarray:
    """(n, T+1, 7) demonstrations: from random starts straight to GOAL, with a random bow that
    vanishes at both ends (so the position std shrinks near the goal)."""
    rng = np.random.default_rng(seed)
    z = np.linspace(0.0, 1.0, n_steps + 1)[:, None]
    out = []
    for _ in range(n):
        start = np.array([rng.uniform(-0.1, 0.1), rng.uniform(-0.1, 0.1),
                          rng.uniform(0.15, 0.25)])
        bow = rng.normal(0.0, 0.02, 3) * np.sin(np.pi * z) * (1 - z)
        p = start + (GOAL - start) * z + bow
        q = np.tile([1.0, 0.0, 0.0, 0.0], (n_steps + 1, 1))
        out.append(np.concatenate([p, q], axis=1))
    return np.array(out)


def fake_context(episodes: int, seed: int = 0, work_dir=None, progress=None,
                 n_steps: int = 20, curve_every: int = 2, curve_episodes: int = 3) -> RunContext:
    """A run context on the fake plant, with the protocol's seed streams."""
    protocol = Protocol(eval_episodes=curve_episodes, curve_every=curve_every,
                        curve_episodes=curve_episodes)
    return RunContext(make_env=lambda: FakeInsertionEnv(n_steps),
                      demos=lambda n, s: fake_demos(n, s, n_steps), seed=seed,
                      train_episodes=episodes, train_seeds=protocol.train_seeds(seed, episodes),
                      curve_budgets=protocol.curve_budgets(episodes),
                      curve_seeds=protocol.curve_seeds(seed),
                      max_episode_steps=n_steps, work_dir=work_dir,
                      progress=progress or (lambda done, total, msg: None))


@pytest.fixture(scope="module")
def promp() -> ProMP:
    return ProMP.fit(list(fake_demos(20, 0)), ProMPConfig(n_basis=8))


@dataclass(frozen=True)
class StepsGate:
    """β = 1 exactly at the listed steps (a scripted gate for the wrapper tests)."""

    steps: tuple[int, ...]

    def __call__(self, inp: GateInput) -> int:
        return int(inp.step in self.steps)


# ----------------------------------------------------------------------------- composition
def test_beta_zero_is_the_nominal_exactly():
    nominal = np.array([0.01, -0.02, 0.03, *yaw_quat(0.3)])
    out = compose(nominal, 0, np.array([0.01, 0.02, 0.03]), np.array([0.1, -0.1, 0.05]))
    assert np.array_equal(out, nominal)
    assert out is not nominal


def test_beta_one_adds_translation_and_left_multiplies_rotation():
    a, b = 0.3, 0.1          # nominal yaw 2a about z; residual rotation 2b about x
    nominal = np.array([0.01, -0.02, 0.03, np.cos(a), 0.0, 0.0, np.sin(a)])
    out = compose(nominal, 1, np.array([0.005, 0.001, -0.002]), np.array([2 * b, 0.0, 0.0]))
    np.testing.assert_allclose(out[:3], [0.015, -0.019, 0.028], atol=1e-15)
    # exp([2b, 0, 0]) ∘ [cos a, 0, 0, sin a] written out (the right product would give +sb·sa):
    cb, sb, ca, sa = np.cos(b), np.sin(b), np.cos(a), np.sin(a)
    np.testing.assert_allclose(out[3:], [cb * ca, sb * ca, -sb * sa, cb * sa], atol=1e-12)


def test_rotation_about_the_same_axis_adds_angles():
    nominal = np.array([0.0, 0.0, 0.0, *yaw_quat(0.4)])
    out = compose(nominal, 1, np.zeros(3), np.array([0.0, 0.0, -0.1]))
    np.testing.assert_allclose(out[3:], yaw_quat(0.3), atol=1e-12)


def test_beta_must_be_binary():
    with pytest.raises(ValueError, match="beta"):
        compose(np.array([0, 0, 0, 1.0, 0, 0, 0]), 2, np.zeros(3), np.zeros(3))


def test_scale_maps_and_clips_the_learner_action():
    scale = ResidualScale(position=0.025, rotation=0.1)
    dp, dw = scale.delta(np.array([1.0, -0.5, 2.0, 0.2, -3.0, 0.0]))
    np.testing.assert_allclose(dp, [0.025, -0.0125, 0.025])
    np.testing.assert_allclose(dw, [0.02, -0.1, 0.0])
    with pytest.raises(ValueError, match=r"\(6,\)"):
        scale.delta(np.zeros(7))


def test_composer_ignores_the_residual_when_gate_is_off(promp):
    comp = ResidualComposer(promp, AlwaysGate(), ResidualScale(), 20)
    env = FakeInsertionEnv()
    obs, _ = env.reset(seed=3)
    comp.begin(obs)
    nom = comp.nominal_action(5)
    assert np.array_equal(comp.action(5, 0, np.ones(6)), nom)
    got = comp.action(5, 1, np.array([1.0, 0, 0, 0, 0, 0]))
    np.testing.assert_allclose(got[:3], nom[:3] + [0.025, 0, 0], atol=1e-15)
    np.testing.assert_allclose(got[3:], nom[3:], atol=1e-12)
    f = comp.features(obs, 0)
    assert f.shape == (FEATURE_DIM,) and f.dtype == np.float32
    np.testing.assert_allclose(f[21:24], (obs[:3] - comp.nominal_action(0)[:3]) / 0.01,
                               rtol=1e-5)


def test_features_carry_the_last_applied_residual(promp):
    comp = ResidualComposer(promp, AlwaysGate(), ResidualScale(), 20)
    obs, _ = FakeInsertionEnv().reset(seed=3)
    comp.begin(obs)
    assert np.array_equal(comp.features(obs, 0)[27:], np.zeros(6))   # nothing applied yet
    u = np.array([0.5, -2.0, 0.1, 0.0, 0.3, -0.3])
    comp.action(0, 1, u)
    np.testing.assert_allclose(comp.features(obs, 1)[27:], np.clip(u, -1, 1), rtol=1e-6)
    comp.action(1, 0, None)                                             # β = 0: no residual
    assert np.array_equal(comp.features(obs, 2)[27:], np.zeros(6))
    comp.begin(obs)                                                     # a new episode
    assert np.array_equal(comp.features(obs, 0)[27:], np.zeros(6))
    short = ResidualComposer(promp, AlwaysGate(), ResidualScale(), 20, last_action_feature=False)
    short.begin(obs)
    assert short.feature_dim == FEATURE_DIM - 6 == short.features(obs, 0).shape[0]


def test_incremental_residual_accumulates_the_learner_changes(promp):
    """``increment`` r: u_t = clip(u_{t-1} + r clip(a_t, ±1), ±1) sets the set-point and the
    next features' u_{t-1}; zero action holds the correction; β = 0 and a new episode reset it."""
    comp = ResidualComposer(promp, AlwaysGate(), ResidualScale(), 20, increment=0.25)
    obs, _ = FakeInsertionEnv().reset(seed=3)
    comp.begin(obs)
    a = np.array([1.0, -3.0, 0.0, 0.0, 0.0, 0.0])
    got = comp.action(0, 1, a)
    np.testing.assert_allclose(got[:3], comp.nominal_action(0)[:3] + 0.025 * np.array(
        [0.25, -0.25, 0.0]), atol=1e-15)
    for step in (1, 2, 3, 4, 5):
        got = comp.action(step, 1, a)
    u = np.array([1.0, -1.0, 0, 0, 0, 0])                    # 6 × 0.25, clipped at ±1
    np.testing.assert_allclose(comp.features(obs, 6)[27:], u, rtol=1e-6)
    np.testing.assert_allclose(got[:3], comp.nominal_action(5)[:3] + 0.025 * u[:3], atol=1e-15)
    held = comp.action(6, 1, np.zeros(6))                    # the zero action holds it
    np.testing.assert_allclose(held[:3], comp.nominal_action(6)[:3] + 0.025 * u[:3], atol=1e-15)
    back = comp.action(7, 1, np.array([-1.0, 0, 0, 0, 0, 0]))
    np.testing.assert_allclose(back[:3] - comp.nominal_action(7)[:3],
                               0.025 * np.array([0.75, -1.0, 0.0]), atol=1e-15)
    comp.action(8, 0, None)
    assert np.array_equal(comp.features(obs, 9)[27:], np.zeros(6))
    with pytest.raises(ValueError, match="NaN"):
        comp.action(9, 1, np.full(6, np.nan))
    with pytest.raises(ValueError, match="last_action_feature"):
        ResidualComposer(promp, AlwaysGate(), ResidualScale(), 20, last_action_feature=False,
                         increment=0.1)
    with pytest.raises(ValueError, match="increment"):
        ResidualComposer(promp, AlwaysGate(), ResidualScale(), 20, increment=0.0)


# ----------------------------------------------------------------------------- gates
def test_make_gate_builds_the_documented_gates(promp):
    assert isinstance(make_gate("none", promp, 20), NoGate)
    assert isinstance(make_gate("always", promp, 20), AlwaysGate)
    dist = make_gate("distance", promp, 20, radius=0.05)
    assert dist == DistanceGate(radius=0.05, goal=(0.0, 0.0, 0.0))
    var = make_gate("variance", promp, 20, eps=0.003)
    assert isinstance(var, VarianceGate) and var.eps == 0.003
    gated = [k for k in range(20) if var(GateInput(k, k / 19, np.zeros(3)))]
    # the fake demonstrations all start apart and end at the goal: only the end is gated
    assert gated and gated == list(range(gated[0], 20)) and gated[0] > 10
    with pytest.raises(ValueError, match="unknown gate"):
        make_gate("distanse", promp, 20)


# ----------------------------------------------------------------------------- semi-MDP
def test_wrapper_skips_ungated_steps_and_sums_their_rewards(promp):
    base = FakeInsertionEnv(n_steps=12, step_reward=True)   # reward of step t (1-based) = t
    env = ResidualEnv(base, promp, StepsGate((3, 4, 8)), ResidualScale(), 12)
    obs, info = env.reset(seed=1)
    assert info["decision"] and info["pre_decision_steps"] == 3
    assert info["pre_decision_return"] == 1 + 2 + 3
    assert env.episode_step == 3 and obs.shape == (FEATURE_DIM,)

    u = np.array([1.0, -1.0, 0.5, 0.0, 0.0, 0.0])
    _, r, term, trunc, info = env.step(u)          # decision at 3; 4 is gated too
    assert (r, info["n_steps"], info["rewards"], term, trunc) == (4.0, 1, [4.0], False, False)
    _, r, term, trunc, info = env.step(u)          # decision at 4; 5, 6, 7 nominal
    assert (r, info["n_steps"], info["episode_step"]) == (5 + 6 + 7 + 8, 4, 8)
    assert info["rewards"] == [5.0, 6.0, 7.0, 8.0] and not (term or trunc)
    _, r, term, trunc, info = env.step(u)          # decision at 8; 9, 10, 11 nominal, then end
    assert (r, info["n_steps"], trunc) == (9 + 10 + 11 + 12, 4, True)
    assert info["episode_return"] == sum(range(1, 13))
    assert env.gated_steps == 3 and env.base_steps == 12

    # What the base env received: the nominal exactly at β = 0, nominal + residual at β = 1.
    comp = env.composer
    for t, a in enumerate(base.actions):
        nom = comp.nominal_action(t)
        if t in (3, 4, 8):
            np.testing.assert_allclose(a[:3], nom[:3] + [0.025, -0.025, 0.0125], atol=1e-15)
        else:
            assert np.array_equal(a, nom), t
    with pytest.raises(RuntimeError, match="finished episode"):
        env.step(u)


def test_episode_without_gated_step_runs_to_the_end_nominally(promp):
    base = FakeInsertionEnv(n_steps=12, step_reward=True)
    env = ResidualEnv(base, promp, NoGate(), ResidualScale(), 12)
    _, info = env.reset(seed=2)
    assert info["decision"] is False
    assert len(base.actions) == 12 and info["episode_return"] == sum(range(1, 13))
    assert info["base"]["pos_error_mm"] > 0 and env.gated_steps == 0
    with pytest.raises(RuntimeError, match="gated step"):
        env.step(np.zeros(6))


def test_always_gate_makes_every_step_a_decision(promp):
    env = ResidualEnv(FakeInsertionEnv(n_steps=6), promp, AlwaysGate(), ResidualScale(), 6)
    _, info = env.reset(seed=0)
    assert info["pre_decision_steps"] == 0
    ks, done = [], False
    while not done:
        _, _, term, trunc, info = env.step(np.zeros(6))
        ks.append(info["n_steps"])
        done = term or trunc
    assert ks == [1] * 6


def test_reset_seeds_are_used_in_order(promp):
    base = FakeInsertionEnv(n_steps=4)
    env = ResidualEnv(base, promp, AlwaysGate(), ResidualScale(), 4, reset_seeds=[11, 12])
    starts = []
    for _ in range(2):
        _, info = env.reset()
        starts.append(info["seed"])
    assert starts == [11, 12]
    ref = FakeInsertionEnv(n_steps=4)
    obs_ref, _ = ref.reset(seed=12)
    assert np.array_equal(base.p, ref.p)
    with pytest.raises(RuntimeError, match="reset seeds"):
        env.reset()


def test_evaluation_policy_applies_the_same_rule_as_the_wrapper(promp):
    """``residual_policy`` + ``rollout`` and ``ResidualEnv`` send identical set-points."""
    def residual(f):
        return np.tanh(f[21:27])          # any deterministic function of the features

    gate = DistanceGate(radius=0.08)
    base_a = FakeInsertionEnv()
    env = ResidualEnv(base_a, promp, gate, ResidualScale(), 20)
    obs, info = env.reset(seed=5)
    done = not info["decision"]
    while not done:
        obs, _, term, trunc, _ = env.step(residual(obs))
        done = term or trunc
    base_b = FakeInsertionEnv()
    policy = residual_policy(ResidualComposer(promp, gate, ResidualScale(), 20), residual)
    out = rollout(base_b, policy, 5, 0)
    assert out.length == 20
    assert np.array_equal(np.array(base_a.actions), np.array(base_b.actions))
    # and the distance gate did switch on during the approach
    assert env.gated_steps > 0 and env.base_steps - env.gated_steps > 0
