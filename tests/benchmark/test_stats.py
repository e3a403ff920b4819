"""Tests for resbench.results.stats: hand-computed values, rliable agreement, bootstrap behaviour."""

import numpy as np
import pytest
import scipy.stats

from resbench.results import stats

# ---------------------------------------------------------------------------------------------
# Point estimates written out by hand


def test_iqm_of_one_to_eight():
    # N = 8, floor(0.25 * 8) = 2 cut from each end: {1, 2} and {7, 8}; mean(3, 4, 5, 6) = 4.5.
    assert stats.iqm(np.arange(1, 9)[:, None]) == pytest.approx(4.5)


def test_iqm_pools_runs_and_tasks():
    # (4 runs, 2 tasks) = the 8 values 0, 0, 0, 0, 1, 1, 10, 100 flattened; cut 2 each end:
    # mean(0, 0, 1, 1) = 0.5, whereas the mean is 112 / 8 = 14.
    scores = np.array([[0, 1], [0, 10], [0, 100], [0, 1]], dtype=float)
    assert stats.iqm(scores) == pytest.approx(0.5)
    assert stats.mean(scores) == pytest.approx(14.0)


def test_iqm_of_five_and_of_fewer_than_four():
    # N = 5: floor(1.25) = 1 cut each end -> mean(2, 3, 4) = 3 (an outlier 100 is cut).
    assert stats.iqm([1, 2, 3, 4, 100]) == pytest.approx(3.0)
    # N = 3: floor(0.75) = 0, nothing cut: IQM is the mean.
    assert stats.iqm([0.0, 0.2, 1.0]) == pytest.approx(0.4)


def test_iqm_matches_scipy_trim_mean_for_every_size():
    rng = np.random.default_rng(3)
    for n in range(1, 25):
        a = rng.random((n, 3))
        assert stats.iqm(a) == pytest.approx(scipy.stats.trim_mean(a, 0.25, axis=None))


def test_mean_is_mean_of_task_means():
    scores = np.array([[0.0, 1.0], [1.0, 1.0]])   # task means 0.5 and 1.0
    assert stats.mean(scores) == pytest.approx(0.75)


def test_probability_of_improvement_by_hand():
    # Task 0: x = (1, 3, 5), y = (2, 3). Pairs (x_i > y_j) + ½ (x_i = y_j):
    #   1: 0 + 0 = 0;  3: 1 + ½ = 1.5;  5: 1 + 1 = 2  -> 3.5 / (3 * 2) = 7/12.
    # Task 1: x = (0, 0, 0), y = (1, 1): x never wins -> 0.
    # Average over tasks: 7/24.
    x = np.array([[1, 0], [3, 0], [5, 0]], dtype=float)
    y = np.array([[2, 1], [3, 1]], dtype=float)
    assert stats.probability_of_improvement(x, y) == pytest.approx(7 / 24)
    assert stats.probability_of_improvement(y, x) == pytest.approx(1 - 7 / 24)


def test_probability_of_improvement_identical_is_half():
    x = np.array([[0.3], [0.3], [0.7]])
    assert stats.probability_of_improvement(x, x) == pytest.approx(0.5)


# ---------------------------------------------------------------------------------------------
# Agreement with rliable (the reference implementation)


def _success_rates(rng, runs, tasks):
    # Discrete success rates k/10, so ties occur as they do in real tables.
    return rng.integers(0, 11, size=(runs, tasks)) / 10.0


def test_point_estimates_match_rliable():
    metrics = pytest.importorskip("rliable.metrics")
    rng = np.random.default_rng(0)
    for runs, tasks in [(1, 1), (3, 1), (5, 4), (10, 3), (7, 2)]:
        s = _success_rates(rng, runs, tasks)
        assert stats.iqm(s) == pytest.approx(metrics.aggregate_iqm(s))
        assert stats.mean(s) == pytest.approx(metrics.aggregate_mean(s))


def test_probability_of_improvement_matches_rliable():
    metrics = pytest.importorskip("rliable.metrics")
    rng = np.random.default_rng(1)
    for n, m, tasks in [(3, 3, 1), (5, 7, 3), (10, 4, 2), (2, 2, 5)]:
        x, y = _success_rates(rng, n, tasks), _success_rates(rng, m, tasks)
        assert stats.probability_of_improvement(x, y) == pytest.approx(
            metrics.probability_of_improvement(x, y))
    same = _success_rates(rng, 4, 2)
    assert stats.probability_of_improvement(same, same) == pytest.approx(
        metrics.probability_of_improvement(same, same))


# ---------------------------------------------------------------------------------------------
# Shape validation


@pytest.mark.parametrize("bad, match", [
    (np.zeros((2, 2, 2)), r"\(runs, tasks\)"),
    (np.zeros((0, 3)), "at least one run"),
    (np.array([[0.1, np.nan]]), "finite"),
])
def test_bad_scores_are_rejected_with_a_reason(bad, match):
    with pytest.raises(ValueError, match=match):
        stats.iqm(bad)


def test_one_dimensional_scores_are_one_task():
    assert stats.as_scores([1, 2, 3]).shape == (3, 1)


def test_probability_of_improvement_needs_the_same_tasks():
    with pytest.raises(ValueError, match="same tasks"):
        stats.probability_of_improvement(np.zeros((3, 2)), np.zeros((3, 3)))


def test_bootstrap_rejects_bad_arguments():
    s = np.ones((3, 1))
    with pytest.raises(TypeError, match="Generator"):
        stats.stratified_bootstrap_ci(s, stats.iqm, 0)
    with pytest.raises(ValueError, match="confidence"):
        stats.stratified_bootstrap_ci(s, stats.iqm, np.random.default_rng(0), confidence=95)
    with pytest.raises(ValueError, match="reps"):
        stats.stratified_bootstrap_ci(s, stats.iqm, np.random.default_rng(0), reps=0)


# ---------------------------------------------------------------------------------------------
# Bootstrap intervals


def test_ci_is_reproducible_and_contains_the_estimate():
    s = _success_rates(np.random.default_rng(2), 10, 3)
    a = stats.stratified_bootstrap_ci(s, stats.iqm, np.random.default_rng(7), reps=500)
    b = stats.stratified_bootstrap_ci(s, stats.iqm, np.random.default_rng(7), reps=500)
    c = stats.stratified_bootstrap_ci(s, stats.iqm, np.random.default_rng(8), reps=500)
    assert a == b
    assert a != c
    assert a[0] <= stats.iqm(s) <= a[1]
    assert a[0] < a[1]


def test_ci_of_constant_scores_is_a_point():
    s = np.full((5, 2), 0.4)
    assert stats.stratified_bootstrap_ci(s, stats.mean, np.random.default_rng(0), reps=50) \
        == pytest.approx((0.4, 0.4))


def test_bootstrap_resamples_runs_within_each_task():
    # Task t holds only values in [10 t, 10 t + 1): a resample that moved a run across tasks
    # would put a value outside its column's range.
    s = np.array([[0.0, 10.0, 20.0], [0.5, 10.5, 20.5], [0.9, 10.9, 20.9]])

    def check(resample):
        assert resample.shape == s.shape
        for t in range(3):
            assert set(resample[:, t]) <= set(s[:, t])
        return float(resample.mean())

    stats.stratified_bootstrap_ci(s, check, np.random.default_rng(0), reps=100)


def test_ci_of_the_mean_covers_the_true_mean_about_95_percent():
    # 200 data sets of N(mu, 1) scores, 20 runs x 3 tasks; the percentile interval of the
    # mean should cover mu about 95 % of the time. Binomial sd of the rate is ~1.5 %, so the
    # band [0.88, 0.99] fails a correct implementation essentially never, and catches
    # intervals that are too narrow (e.g. not resampling) or too wide.
    rng = np.random.default_rng(12345)
    mu, trials, covered = 0.3, 200, 0
    for _ in range(trials):
        s = rng.normal(mu, 1.0, size=(20, 3))
        lo, hi = stats.stratified_bootstrap_ci(s, stats.mean, rng, reps=300)
        covered += lo <= mu <= hi
    assert 0.88 <= covered / trials <= 0.99


def test_poi_ci_is_reproducible_bounded_and_contains_the_estimate():
    rng = np.random.default_rng(4)
    x, y = _success_rates(rng, 8, 2), _success_rates(rng, 6, 2)
    a = stats.probability_of_improvement_ci(x, y, np.random.default_rng(1), reps=400)
    assert a == stats.probability_of_improvement_ci(x, y, np.random.default_rng(1), reps=400)
    assert 0.0 <= a[0] <= stats.probability_of_improvement(x, y) <= a[1] <= 1.0


def test_poi_ci_of_a_dominating_method_is_one():
    x, y = np.array([[0.9], [0.8], [1.0]]), np.array([[0.1], [0.2]])
    assert stats.probability_of_improvement_ci(x, y, np.random.default_rng(0), reps=50) \
        == pytest.approx((1.0, 1.0))


def test_derive_seed_depends_on_the_key_only():
    a = np.random.default_rng(stats.derive_seed(0, "t", "m", 10)).random()
    assert a == np.random.default_rng(stats.derive_seed(0, "t", "m", 10)).random()
    assert a != np.random.default_rng(stats.derive_seed(0, "t", "m", 20)).random()
    assert a != np.random.default_rng(stats.derive_seed(1, "t", "m", 10)).random()
