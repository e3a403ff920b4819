"""Do a submission's claims agree with the operator's re-measurements? One test, all seeds.

Per seed ``i`` a submission claims ``k_i`` successes on the protocol's ``n_i`` public evaluation
episodes; ``leaderboard verify`` re-runs that seed's policy on ``M_i`` hidden episodes and counts
``m_i`` successes. If the claim is honest, the public and the hidden episodes are draws of the
same task distribution run by the same policy, so both counts are binomial with one unknown rate
``p_i`` — the null hypothesis H0_i. An inflated (or deflated) claim, or a policy that is not the
one that produced the claim (trained longer, tuned on the public seeds), breaks it.

The family of tests
-------------------
- **Per seed, Fisher's exact test** (Fisher 1935). Conditional on the seed's total
  ``s_i = k_i + m_i`` the public count is hypergeometric under H0_i whatever ``p_i`` is::

      P(k_i = k | s_i) = C(s_i, k) C(N_i − s_i, n_i − k) / C(N_i, n_i),   N_i = n_i + M_i

  two-sided p-value: twice the smaller tail, ``min(1, 2 min(P(K ≤ k_i), P(K ≥ k_i)))``.
- **Pooled over the seeds, the exact stratified (Mantel–Haenszel-type) conditional test**:
  ``T = Σ_i k_i`` is, given every ``s_i``, a sum of independent hypergeometrics, so its exact null
  law is their convolution (again free of the ``p_i``); two-sided p-value as above. A small
  inflation of every seed (each within its own noise) adds up here.

An entry is **verified** when none of these ``K + 1`` hypotheses is rejected by the
Holm–Bonferroni procedure at family-wise level ``ALPHA = 0.05`` (Holm 1979). Holm controls the
family-wise error under any dependence between the tests (the pooled test depends on the seeds'),
and "no rejection" happens exactly when the smallest p-value exceeds ``ALPHA / (K + 1)`` — the
decision is Bonferroni's; Holm only names more of the disagreeing seeds. Both tests are exact and
conditional, hence conservative: the false-alarm rate on honest submissions is at most 5 %
whatever the seeds' rates (measured by ``resbench.leaderboard.power``).

Two-sided, because the board ranks the **re-measured** score: an inflated claim gains nothing
there, but a policy better than its claims (trained beyond the budget) would, and shows as a
claim *below* its re-measurement.

What no test on 50 public episodes can do: the claim itself is a 50-episode sample, so a shift
of a few points per seed is inside its own noise however many hidden episodes are run
(``resbench.leaderboard.power`` measures the detection power of the +0.1 cheat).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np
from scipy.stats import hypergeom

ALPHA = 0.05
"""Family-wise error rate of the test over all seeds (and the pooled test)."""
REPLAY_TOLERANCE = 1
"""Public episodes a seed's replay may differ from its claim on and still verify
(``resbench.leaderboard.verify``, step 5)."""
TEST_NAME = "fisher-exact per seed + exact stratified pooled, holm, alpha 0.05"
"""How verification files name this test."""


@dataclass(frozen=True)
class SeedCounts:
    """One seed: claimed public successes and re-measured hidden ones."""

    seed: int
    claimed_successes: int
    """``k``: successes the submission claims on the public evaluation set."""
    public_episodes: int
    """``n``: episodes of the public evaluation set."""
    hidden_successes: int
    """``m``: successes re-measured on hidden episodes."""
    hidden_episodes: int
    """``M``: hidden episodes re-measured."""

    def __post_init__(self) -> None:
        if not (0 <= self.claimed_successes <= self.public_episodes and self.public_episodes >= 1
                and 0 <= self.hidden_successes <= self.hidden_episodes
                and self.hidden_episodes >= 1):
            raise ValueError(f"seed {self.seed}: need 0 <= k <= n, 0 <= m <= M and n, M >= 1, got "
                             f"k={self.claimed_successes} n={self.public_episodes} "
                             f"m={self.hidden_successes} M={self.hidden_episodes}")


@dataclass(frozen=True)
class Agreement:
    """The outcome of ``agreement`` (module docstring)."""

    verified: bool
    """True when Holm rejects none of the K + 1 hypotheses at ``alpha``."""
    seed_p: tuple[float, ...]
    """Two-sided Fisher p-value per seed, in the order given."""
    pooled_p: float
    """Two-sided p-value of the pooled exact stratified test."""
    rejected_seeds: tuple[int, ...]
    """Seeds whose own hypothesis Holm rejects."""
    pooled_rejected: bool
    """Whether Holm rejects the pooled hypothesis."""
    alpha: float


def _null_pmf(c: SeedCounts) -> tuple[int, np.ndarray]:
    """``(lo, pmf)``: the hypergeometric law of ``k`` given ``s = k + m`` on ``lo, lo + 1, ...``."""
    n, big_n = c.public_episodes, c.public_episodes + c.hidden_episodes
    s = c.claimed_successes + c.hidden_successes
    lo, hi = max(0, s - c.hidden_episodes), min(s, n)
    ks = np.arange(lo, hi + 1)
    pmf = hypergeom.pmf(ks, big_n, s, n)
    return lo, pmf / pmf.sum()


def _two_sided(lo: int, pmf: np.ndarray, observed: int) -> float:
    """``min(1, 2 min(P(X ≤ x), P(X ≥ x)))`` for ``X`` with ``pmf`` on ``lo, lo + 1, ...``."""
    i = observed - lo
    below, above = float(pmf[:i + 1].sum()), float(pmf[i:].sum())
    return min(1.0, 2.0 * min(below, above))


def seed_p_value(c: SeedCounts) -> float:
    """Two-sided Fisher exact p-value of one seed (module docstring)."""
    lo, pmf = _null_pmf(c)
    return _two_sided(lo, pmf, c.claimed_successes)


def pooled_p_value(counts: Sequence[SeedCounts]) -> float:
    """Two-sided p-value of ``T = Σ k_i`` under its exact conditional law (module docstring)."""
    lo_t, pmf_t = 0, np.ones(1)
    for c in counts:
        lo, pmf = _null_pmf(c)
        lo_t, pmf_t = lo_t + lo, np.convolve(pmf_t, pmf)
    return _two_sided(lo_t, pmf_t, sum(c.claimed_successes for c in counts))


def holm(p_values: Sequence[float], alpha: float = ALPHA) -> list[bool]:
    """Holm's step-down rejections: sort ascending, reject while ``p_(j) <= alpha / (m − j)``
    (j = 0, 1, ...), stop at the first that is not."""
    m = len(p_values)
    out = [False] * m
    for j, i in enumerate(sorted(range(m), key=lambda i: p_values[i])):
        if p_values[i] > alpha / (m - j):
            break
        out[i] = True
    return out


def agreement(counts: Sequence[SeedCounts], alpha: float = ALPHA) -> Agreement:
    """Test the claims of all seeds at once (module docstring)."""
    if not counts:
        raise ValueError("agreement needs at least one seed")
    if not 0 < alpha < 1:
        raise ValueError(f"alpha must lie in (0, 1), got {alpha}")
    seed_p = [seed_p_value(c) for c in counts]
    pooled = pooled_p_value(counts)
    rejected = holm(seed_p + [pooled], alpha)
    return Agreement(verified=not any(rejected), seed_p=tuple(seed_p), pooled_p=pooled,
                     rejected_seeds=tuple(c.seed for c, r in zip(counts, rejected) if r),
                     pooled_rejected=rejected[-1], alpha=alpha)
