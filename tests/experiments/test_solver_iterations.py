"""``experiments/solver_iterations.py`` patches the engine's iteration count from outside the
library: the engine built under the patch uses it, and the library's count comes back after."""

from __future__ import annotations

import resbench.tasks.sim.sapien_engine as se
from resbench.tasks.block_insertion import ROBOT
from resbench.tasks.env import TaskEnv


def test_patched_count_reaches_the_engine_and_is_put_back(experiment):
    si, library = experiment("solver_iterations"), se.SOLVER_POSITION_ITERATIONS
    old = si.set_iterations("sapien", 4)
    try:
        env = TaskEnv("block-insertion", "sapien")
        try:
            assert env.engine._arts[ROBOT].handle.get_solver_position_iterations() == 4
        finally:
            env.close()
    finally:
        si.set_iterations("sapien", old)
    assert old == library and se.SOLVER_POSITION_ITERATIONS == library


def test_measure_reports_the_episodes_and_restores_the_count(experiment):
    si, library = experiment("solver_iterations"), se.SOLVER_POSITION_ITERATIONS
    ref = si.measure("sapien", library, episodes=1, gain=0.5, start=60, rounds=0)
    res = si.measure("sapien", 4, episodes=1, gain=0.5, start=60, rounds=0)
    assert se.SOLVER_POSITION_ITERATIONS == library
    row = si.summary(ref, res)
    assert row["iterations"] == 4 and row["scripted_residual"]["episodes"] == 1
    # another count is other physics: the same reset ends elsewhere (not bit for bit)
    assert row["scripted_residual"]["tip_end_distance_to_reference_mm_max"] > 0
    assert si.summary(ref, ref)["scripted_residual"]["tip_end_distance_to_reference_mm_max"] == 0
