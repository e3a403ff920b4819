"""Scripted kinesthetic-style demonstrations of block insertion, in the target frame.

A person guiding the arm starts from wherever the arm is, swings over to a point above the hole by
a path of their own choosing, slows down, and inserts straight down; their hand trembles a little,
less when they concentrate at the hole. The demonstrator reproduces that, per demonstration:

- start: the episode start pose of the tip (the env's own ``sample_layout``), in the target frame;
- approach (phase 0 → t_pre, t_pre ~ U(0.50, 0.62)): minimum-jerk from the start to a pre-insertion
  point (0, 0, h_pre), h_pre ~ U(0.04, 0.06) m, plus a random bulge b·sin(π s) — b has a lateral
  part ~ N(0, 6 cm) and a vertical part ~ U(0, 8 cm) — so approach paths differ broadly;
- insertion (t_pre → t_pre + U(0.15, 0.20)): minimum-jerk straight down to (0, 0, −depth);
- hold at the bottom until phase 1;
- orientation: minimum-jerk slerp from the start orientation to the inserted one, done at t_pre;
- tremor: smooth Gaussian noise (white noise low-pass filtered, σ_filter = 4 samples) of 4 mm /
  1.5° far from the hole, fading to 0.3 mm / 0.1° from t_pre on.

The variance of these demonstrations is large on the approach and ≈ 0.3 mm laterally during the
insertion: the structure the variance gate keys on.
"""

from __future__ import annotations

import numpy as np
from scipy.ndimage import gaussian_filter1d

from resbench.tasks.block_insertion import Q_GOAL, BlockInsertionConfig, sample_layout
from resbench.tasks.geometry import quat_conj, quat_exp, quat_log, quat_mul, quat_normalize

GENERATOR_VERSION = 1
"""Bumped whenever the demonstrator changes, so cached datasets are not reused across changes."""


def _min_jerk(s: np.ndarray) -> np.ndarray:
    """Minimum-jerk time scaling 10 s³ − 15 s⁴ + 6 s⁵ on s ∈ [0, 1] (Flash & Hogan 1985)."""
    s = np.clip(s, 0.0, 1.0)
    return s**3 * (10 - 15 * s + 6 * s**2)


def _smooth_noise(rng: np.random.Generator, n: int, dims: int) -> np.ndarray:
    """Unit-std smooth noise (n, dims)."""
    x = gaussian_filter1d(rng.standard_normal((n, dims)), sigma=4.0, axis=0, mode="nearest")
    return x / np.maximum(x.std(axis=0, keepdims=True), 1e-12)


def demonstrate(cfg: BlockInsertionConfig, rng: np.random.Generator) -> np.ndarray:
    """One demonstration: (T + 1, 7) tip poses [x y z qw qx qy qz] in the target frame at phases
    k / T, k = 0..T, T = ``cfg.episode_steps``; row 0 is the episode's start pose."""
    T = cfg.episode_steps
    z = np.arange(T + 1) / T
    start = sample_layout(cfg, rng).tip_start_in_target
    p0, q0 = start.p, start.q

    t_pre = rng.uniform(0.50, 0.62)
    t_ins = t_pre + rng.uniform(0.15, 0.20)
    p_pre = np.array([0.0, 0.0, rng.uniform(0.04, 0.06)])
    p_goal = np.array([0.0, 0.0, -cfg.hole_depth])

    d = p_pre - p0
    lateral = np.cross(d, [0.0, 0.0, 1.0])
    lateral /= max(np.linalg.norm(lateral), 1e-9)
    bulge = rng.normal(0.0, 0.06) * lateral + np.array([0.0, 0.0, rng.uniform(0.0, 0.08)])

    s_app = _min_jerk(z / t_pre)
    s_ins = _min_jerk((z - t_pre) / (t_ins - t_pre))
    p = p0 + np.outer(s_app, d) + np.outer(np.sin(np.pi * s_app), bulge)
    p += np.outer(s_ins, p_goal - p_pre)

    far = np.clip((t_pre - z) / t_pre, 0.0, 1.0)[:, None]  # 1 at the start, 0 from t_pre on
    amp_p = 0.004 * far + 0.0003 * (1 - far)
    amp_r = np.deg2rad(1.5) * far + np.deg2rad(0.1) * (1 - far)
    noise_p = amp_p * _smooth_noise(rng, T + 1, 3)
    noise_r = amp_r * _smooth_noise(rng, T + 1, 3)
    noise_p[0] = noise_r[0] = 0.0  # the start is where the arm is
    p = p + noise_p

    r_total = quat_log(quat_mul(quat_conj(q0), Q_GOAL))  # q(s) = q0 ∘ exp(s log(q0⁻¹ q_goal))
    q = np.array([quat_normalize(quat_mul(quat_exp(nr), quat_mul(q0, quat_exp(s * r_total))))
                  for s, nr in zip(s_app, noise_r)])
    return np.concatenate([p, q], axis=1)


def generate_demos(cfg: BlockInsertionConfig, n: int, seed: int) -> np.ndarray:
    """``n`` demonstrations (n, T + 1, 7), one independent generator each from ``seed``."""
    if n < 2:
        raise ValueError(f"need at least 2 demonstrations to fit a distribution, got n={n}")
    children = np.random.SeedSequence(seed).spawn(n)
    return np.stack([demonstrate(cfg, np.random.default_rng(c)) for c in children])
