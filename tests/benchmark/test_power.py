"""Paired differences and the minimum detectable difference, against arithmetic written out."""

from __future__ import annotations

import math

import numpy as np
import pytest

from resbench.results import power


def test_pairs_are_taken_seed_by_seed():
    seeds, d = power.paired_differences({0: 0.5, 1: 0.6, 2: 0.7, 5: 0.9}, {2: 0.6, 0: 0.4, 1: 0.4})
    assert seeds == [0, 1, 2]
    np.testing.assert_allclose(d, [0.1, 0.2, 0.1])


def test_minimum_detectable_difference_by_hand():
    # d = [0.1, 0.2, 0.1]: sd = sqrt(((-1/30)^2 * 2 + (2/30)^2) / 2) = 0.0577350
    # t(0.975, 2) = 4.302653, t(0.80, 2) = 1.060660 (t tables)
    # MDD = (4.302653 + 1.060660) * 0.0577350 / sqrt(3) = 0.178777
    sd = float(np.std([0.1, 0.2, 0.1], ddof=1))
    assert sd == pytest.approx(0.0577350, abs=1e-6)
    assert power.minimum_detectable_difference(sd, 3) == pytest.approx(0.178777, abs=1e-5)
    # many seeds: the normal quantiles, (1.959964 + 0.841621) * sd / sqrt(n)
    assert power.minimum_detectable_difference(0.2, 10_000) == pytest.approx(
        2.801585 * 0.2 / 100, rel=1e-3)
    assert math.isnan(power.minimum_detectable_difference(0.2, 1))
    assert math.isnan(power.minimum_detectable_difference(math.nan, 5))


@pytest.mark.parametrize("delta,sd", [(0.05, 0.1), (0.015, 0.2), (0.3, 0.1)])
def test_seeds_needed_is_the_first_count_whose_mdd_is_small_enough(delta, sd):
    n = power.seeds_needed(delta, sd)
    assert n >= 2 and power.minimum_detectable_difference(sd, n) <= delta
    if n > 2:
        assert power.minimum_detectable_difference(sd, n - 1) > delta
    assert power.seeds_needed(-delta, sd) == n


def test_seeds_needed_edge_cases():
    assert power.seeds_needed(0.0, 0.1) is None
    assert power.seeds_needed(0.1, math.nan) is None
    assert power.seeds_needed(0.1, 0.0) == 2
    assert power.seeds_needed(1e-9, 1.0) is None                 # beyond MAX_SEEDS


def test_the_paired_ci_resamples_pairs():
    d = np.array([0.1, 0.2, 0.1, 0.0, 0.3])
    mean, lo, hi = power.paired_mean_ci(d, np.random.default_rng(0), reps=4000)
    assert mean == pytest.approx(0.14) and lo < mean < hi
    assert d.min() <= lo and hi <= d.max()
    again = power.paired_mean_ci(d, np.random.default_rng(0), reps=4000)
    assert again == (mean, lo, hi)
    with pytest.raises(TypeError):
        power.paired_mean_ci(d, 0)
    assert power.paired_mean_ci(np.array([0.2, 0.2]), np.random.default_rng(1))[1:] == (0.2, 0.2)
