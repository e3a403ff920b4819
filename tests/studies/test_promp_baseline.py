"""Slow studies (``pytest -m slow``): the benchmark's headline properties, on the full task.

Not part of the default run; the numbers reported in the README come from the benchmark
commands (``benchmark run``, ``benchmark study block-insertion``), these tests only guard the properties.
"""

import numpy as np
import pytest

from resbench.cell import Cell
from resbench.runner import run_cell


@pytest.mark.slow
@pytest.mark.parametrize("backend", ["pybullet", "sapien"])
def test_promp_alone_rarely_inserts_with_low_gains(backend):
    """With the default low gains the nominal ProMP tracks with ~1 cm of error: it should
    almost never insert (the seed study reports 0 %)."""
    rates, lateral = [], []
    for seed in (0, 1, 2):
        rec = run_cell(Cell(task="block-insertion-v1", method="promp", backend=backend,
                            seed=seed))                   # the protocol's 50 episodes
        rates.append(rec["success_rate"])
        lateral += [e["metrics"]["lateral_mm"] for e in rec["episodes"]]
    assert np.mean(rates) <= 0.1, rates
    assert np.median(lateral) > 3.0, lateral   # the tracking error, not bad luck
