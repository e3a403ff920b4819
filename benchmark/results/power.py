"""Paired comparisons of two arms over seeds, and what a table of so many seeds can resolve.

Within a study's seed every arm shares the prior, the training resets and the evaluation
episodes, so two arms are compared seed by seed: ``d_s = x_s − y_s``. Pure functions; any
randomness comes from an ``np.random.Generator`` argument.

**Minimum detectable difference.** For a two-sided paired t-test at level α with n seeds and
a spread ``σ_d`` of the paired differences, the smallest true mean difference found with
probability ``power`` is (Colas, Sigaud & Oudeyer 2018, "How many random seeds? Statistical
power analysis in deep reinforcement learning experiments", arXiv:1806.08295, § 4, with the
paired differences in place of the two samples)::

    MDD(n) = (t_{1−α/2, n−1} + t_{power, n−1}) · σ_d / √n

and the seeds a gap δ needs are the smallest n with ``MDD(n) ≤ |δ|``. ``σ_d`` is the sample
standard deviation of the measured paired differences (so a table of 3 seeds states its own
power from a 2-degree-of-freedom estimate; the more seeds, the firmer that number).
"""

from __future__ import annotations

import math

import numpy as np
from scipy import stats as sps

MAX_SEEDS = 100_000
"""``seeds_needed`` gives up (returns None) beyond this many seeds."""


def paired_differences(x: dict[int, float], y: dict[int, float]) -> tuple[list[int], np.ndarray]:
    """The seeds both arms ran (ascending) and ``x[s] − y[s]`` on them."""
    seeds = sorted(set(x) & set(y))
    return seeds, np.array([x[s] - y[s] for s in seeds], dtype=float)


def paired_mean_ci(d, rng: np.random.Generator, reps: int = 2000,
                   confidence: float = 0.95) -> tuple[float, float, float]:
    """``(mean, low, high)``: the mean paired difference and the percentile interval of its
    bootstrap over seeds (the seeds resampled with replacement, each keeping its pair)."""
    if not isinstance(rng, np.random.Generator):
        raise TypeError("rng must be a numpy Generator (np.random.default_rng(seed))")
    d = np.asarray(d, dtype=float)
    if d.ndim != 1 or d.size == 0:
        raise ValueError(f"paired differences must be a non-empty 1-D array, got shape {d.shape}")
    means = d[rng.integers(0, d.size, size=(reps, d.size))].mean(axis=1)
    a = (1 - confidence) / 2
    return float(d.mean()), float(np.quantile(means, a)), float(np.quantile(means, 1 - a))


def minimum_detectable_difference(sd: float, n: int, alpha: float = 0.05,
                                  power: float = 0.8) -> float:
    """``MDD(n)`` of the module docstring; NaN for fewer than 2 seeds or an undefined spread."""
    if n < 2 or not math.isfinite(sd):
        return math.nan
    t = sps.t.ppf(1 - alpha / 2, n - 1) + sps.t.ppf(power, n - 1)
    return float(t * sd / math.sqrt(n))


def seeds_needed(delta: float, sd: float, alpha: float = 0.05, power: float = 0.8) -> int | None:
    """The fewest seeds (≥ 2) whose ``MDD`` is at most ``|delta|``; None when ``delta`` is 0,
    the spread undefined, or more than ``MAX_SEEDS`` would be needed."""
    if not (math.isfinite(sd) and math.isfinite(delta)) or delta == 0:
        return None
    if sd == 0:
        return 2
    lo, hi = 2, 2
    while minimum_detectable_difference(sd, hi, alpha, power) > abs(delta):
        lo, hi = hi, hi * 2
        if hi > MAX_SEEDS:
            return None
    while lo < hi:                                   # MDD falls with n: bisect the first n
        mid = (lo + hi) // 2
        if minimum_detectable_difference(sd, mid, alpha, power) <= abs(delta):
            hi = mid
        else:
            lo = mid + 1
    return lo
