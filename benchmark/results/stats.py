"""Aggregate statistics for benchmark scores, following rliable (Agarwal et al., 2021).

Every function takes scores shaped ``(runs, tasks)``: one row per independent run (seed), one
column per task, as rliable's ``metrics.py`` does. Functions are pure; any randomness comes from
an ``np.random.Generator`` argument. No I/O and no plotting here (see ``tables`` and ``plot``).

Reference: R. Agarwal, M. Schwarzer, P. S. Castro, A. Courville, M. G. Bellemare, "Deep
Reinforcement Learning at the Edge of the Statistical Precipice", NeurIPS 2021, and its library
``rliable`` (https://github.com/google-research/rliable), whose definitions these reproduce.
"""

from __future__ import annotations

from typing import Callable

import hashlib

import numpy as np

Statistic = Callable[[np.ndarray], float]
"""A function of a ``(runs, tasks)`` score array returning one number, e.g. ``iqm``."""

__all__ = [
    "Statistic",
    "as_scores",
    "derive_seed",
    "iqm",
    "mean",
    "stratified_bootstrap_ci",
    "probability_of_improvement",
    "probability_of_improvement_ci",
]


def as_scores(scores, name: str = "scores") -> np.ndarray:
    """Return ``scores`` as a float array shaped ``(runs, tasks)``, or raise ``ValueError``.

    A 1-D input is taken as the runs of a single task (shape ``(runs, 1)``). Scores must be
    finite and there must be at least one run and one task.
    """
    a = np.asarray(scores, dtype=float)
    if a.ndim == 1:
        a = a[:, None]
    if a.ndim != 2:
        raise ValueError(
            f"{name} must be shaped (runs, tasks) (or (runs,) for one task), got shape {a.shape}")
    if a.shape[0] < 1 or a.shape[1] < 1:
        raise ValueError(f"{name} needs at least one run and one task, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        bad = np.argwhere(~np.isfinite(a))[:5].tolist()
        raise ValueError(
            f"{name} must be finite; non-finite entries at (run, task) {bad}: drop missing runs "
            f"before aggregating instead of filling them with NaN")
    return a


def iqm(scores) -> float:
    """Interquartile mean over all ``runs × tasks`` entries (rliable ``aggregate_iqm``).

    IQM = mean of the entries left after discarding the lowest and highest 25 % of the flattened
    array, i.e. ``scipy.stats.trim_mean(scores, 0.25, axis=None)``. ``trim_mean`` cuts
    ``floor(0.25 · N)`` entries from each end, so for N < 4 entries the IQM equals the mean.
    """
    # Written out rather than calling scipy.stats.trim_mean (same definition: k = floor(0.25·N)
    # entries cut from each end of the sorted values), which costs ~20x more per call and is
    # called thousands of times inside a bootstrap. Tests check it against scipy and rliable.
    flat = np.sort(as_scores(scores), axis=None)
    k = int(0.25 * flat.size)
    return float(np.mean(flat[k:flat.size - k]))


def mean(scores) -> float:
    """Mean over tasks of the per-task mean over runs (rliable ``aggregate_mean``).

    For a rectangular ``(runs, tasks)`` array this equals the mean of all entries.
    """
    return float(np.mean(np.mean(as_scores(scores), axis=0)))


def derive_seed(root_seed: int, *key) -> np.random.SeedSequence:
    """A ``SeedSequence`` from ``root_seed`` and a key (e.g. task, method, budget).

    The stream depends only on the root seed and the key's ``str`` values, not on how many other
    streams were drawn before, so an interval computed for one table row is the same whatever
    other rows the table holds. Use ``np.random.default_rng(derive_seed(...))``.
    """
    digest = hashlib.sha256("\x1f".join(map(str, key)).encode()).digest()
    words = [int.from_bytes(digest[i:i + 4], "little") for i in range(0, 16, 4)]
    return np.random.SeedSequence([int(root_seed), *words])


def _check_bootstrap_args(reps: int, confidence: float) -> None:
    if not isinstance(reps, (int, np.integer)) or reps < 1:
        raise ValueError(f"reps must be a positive integer, got {reps!r}")
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), e.g. 0.95, got {confidence!r}")


def _stratified_indices(rng: np.random.Generator, n_runs: int, n_tasks: int,
                        reps: int) -> np.ndarray:
    """Run indices ``(reps, runs, tasks)`` drawn with replacement independently per task."""
    return rng.integers(0, n_runs, size=(reps, n_runs, n_tasks))


def _percentile_interval(values: np.ndarray, confidence: float) -> tuple[float, float]:
    """Percentile bootstrap interval: the (1 − c)/2 and (1 + c)/2 quantiles of ``values``."""
    alpha = 1.0 - confidence
    lo, hi = np.percentile(values, [100.0 * alpha / 2.0, 100.0 * (1.0 - alpha / 2.0)])
    return float(lo), float(hi)


def _require_generator(rng) -> None:
    if not isinstance(rng, np.random.Generator):
        raise TypeError(
            f"rng must be a numpy Generator (np.random.default_rng(seed)), got {type(rng).__name__}")


def stratified_bootstrap_ci(scores, statistic: Statistic, rng: np.random.Generator,
                            reps: int = 2000, confidence: float = 0.95) -> tuple[float, float]:
    """Stratified-bootstrap percentile confidence interval ``(lo, hi)`` of ``statistic(scores)``.

    Each of the ``reps`` bootstrap samples resamples the runs *within each task* with
    replacement, independently across tasks (strata = tasks), so every task keeps its number of
    runs; ``statistic`` is evaluated on each ``(runs, tasks)`` resample and the interval is the
    ``(1 − confidence)/2`` and ``(1 + confidence)/2`` percentiles of those values — rliable's
    ``StratifiedBootstrap`` with its default ``method='percentile'``.

    Args:
        scores: ``(runs, tasks)`` array (1-D = runs of one task).
        statistic: function of a ``(runs, tasks)`` array returning a number, e.g. ``iqm``.
        rng: the source of randomness; the same seeded generator gives the same interval.
        reps: number of bootstrap resamples.
        confidence: coverage of the interval, in (0, 1).
    """
    _require_generator(rng)
    _check_bootstrap_args(reps, confidence)
    s = as_scores(scores)
    n_runs, n_tasks = s.shape
    idx = _stratified_indices(rng, n_runs, n_tasks, reps)
    cols = np.arange(n_tasks)
    values = np.fromiter((statistic(s[idx[r], cols]) for r in range(reps)), dtype=float,
                         count=reps)
    return _percentile_interval(values, confidence)


def _poi_per_task(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """``P(X > Y) + ½ P(X = Y)`` for each task (column) of ``x (n, T)`` and ``y (m, T)``."""
    # Pairwise over runs: (n, 1, T) vs (1, m, T). Equals the Mann-Whitney U statistic of x
    # against y divided by n·m, which is what rliable computes with scipy.stats.mannwhitneyu.
    gt = (x[:, None, :] > y[None, :, :]).mean(axis=(0, 1))
    eq = (x[:, None, :] == y[None, :, :]).mean(axis=(0, 1))
    return gt + 0.5 * eq


def _check_pair(x, y) -> tuple[np.ndarray, np.ndarray]:
    x = as_scores(x, "x")
    y = as_scores(y, "y")
    if x.shape[1] != y.shape[1]:
        raise ValueError(
            f"x and y must score the same tasks: x has {x.shape[1]} task columns, y has "
            f"{y.shape[1]} (shapes {x.shape} and {y.shape}); runs may differ, tasks may not")
    return x, y


def probability_of_improvement(x, y) -> float:
    """Probability that algorithm X beats algorithm Y on a random task (rliable definition).

    ``PoI = (1/T) Σ_t [P(X_t > Y_t) + ½ P(X_t = Y_t)]``, where for task ``t`` the probability is
    over a run of X and a run of Y drawn independently, i.e. the Mann-Whitney U statistic
    ``U_t = Σ_i Σ_j [x_it > y_jt] + ½ [x_it = y_jt]`` divided by ``n · m``.

    Args:
        x: ``(n, tasks)`` scores of X.
        y: ``(m, tasks)`` scores of Y; the run counts ``n`` and ``m`` may differ.
    """
    x, y = _check_pair(x, y)
    return float(np.mean(_poi_per_task(x, y)))


def probability_of_improvement_ci(x, y, rng: np.random.Generator, reps: int = 2000,
                                  confidence: float = 0.95) -> tuple[float, float]:
    """Stratified-bootstrap percentile interval of ``probability_of_improvement(x, y)``.

    The runs of X and of Y are resampled with replacement independently of each other and
    independently per task (rliable's ``StratifiedIndependentBootstrap``), then the percentile
    interval is taken as in ``stratified_bootstrap_ci``.
    """
    _require_generator(rng)
    _check_bootstrap_args(reps, confidence)
    x, y = _check_pair(x, y)
    n_tasks = x.shape[1]
    ix = _stratified_indices(rng, x.shape[0], n_tasks, reps)
    iy = _stratified_indices(rng, y.shape[0], n_tasks, reps)
    cols = np.arange(n_tasks)
    values = np.fromiter(
        (np.mean(_poi_per_task(x[ix[r], cols], y[iy[r], cols])) for r in range(reps)),
        dtype=float, count=reps)
    return _percentile_interval(values, confidence)
