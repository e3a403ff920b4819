"""``experiments/hand_solver_iterations.py`` and ``experiments/ppo_run_iterations.py`` patch the
engine's iteration count from outside the library: in this process, and in every process a run
starts."""

from __future__ import annotations

import os
import subprocess
import sys

import resbench.tasks.sim.sapien_engine as se
from resbench.bench.hand_task import teacher_episodes


def test_hand_env_is_built_at_the_count_and_the_count_is_put_back(experiment):
    hs, library = experiment("hand_solver_iterations"), se.SOLVER_POSITION_ITERATIONS
    env, teacher = hs.build("write-on-paper", "sapien", 4)
    try:
        assert se.SOLVER_POSITION_ITERATIONS == library
        hand = env.task.robot.name
        assert env.engine._arts[hand].handle.get_solver_position_iterations() == 4
        ref = teacher_episodes(env, teacher, [0])
        again = teacher_episodes(env, teacher, [0])
    finally:
        env.close()
    row = hs.compare(ref, again)                    # the same physics: the same episode
    assert row["same_outcome"] == 1 and row["max_tip_error_abs_diff_max"] == 0.0
    moved = [{**ref[0], "max_tip_error": ref[0]["max_tip_error"] + 0.01,
              "success": not ref[0]["success"]}]
    row = hs.compare(ref, moved)
    assert row["same_outcome"] == 0
    assert abs(row["max_tip_error_abs_diff_max"] - 0.01) < 1e-12


def test_sitecustomize_patch_reaches_a_spawned_process(experiment, tmp_path):
    pr = experiment("ppo_run_iterations")
    (tmp_path / "sitecustomize.py").write_text(pr.SITECUSTOMIZE)
    code = ("import multiprocessing as mp, sys; sys.path.insert(0, sys.argv[1]);"
            "import ppo_run_iterations as pr\n"
            "if __name__ == '__main__':\n"
            "    with mp.get_context('spawn').Pool(1) as pool:\n"
            "        print(pr.get_iterations('sapien'), "
            "pool.apply(pr.get_iterations, ('sapien',)))")
    folder = os.path.dirname(pr.__file__)

    def run(patch: str | None) -> str:
        env = {k: v for k, v in os.environ.items() if k != pr.PATCH_ENV}
        env["PYTHONPATH"] = os.pathsep.join([str(tmp_path), folder])   # as the run sets it
        if patch:
            env[pr.PATCH_ENV] = patch
        return subprocess.run([sys.executable, "-c", code, folder], env=env, text=True,
                              capture_output=True, check=True).stdout.split()

    assert run("sapien:4") == ["4", "4"]
    assert run(None) == [str(se.SOLVER_POSITION_ITERATIONS)] * 2
