"""``benchmark bench solver-iterations`` on a short real run: the counts' episodes paired with
the reference's, the engine built at each count through the task config, and a resume that
keeps what was measured."""

from __future__ import annotations

import json

from resbench.bench import solver_iterations as m
from resbench.cli import main


def test_a_short_measurement_pairs_the_counts_and_resumes(tmp_path, capsys):
    out = tmp_path / "si.json"
    args = ["bench", "solver-iterations", "trigger-lever", "--backend", "pybullet",
            "--iterations", "50", "2", "--episodes", "2", "--rounds", "1",
            "--speed-episodes", "1", "--json", str(out)]
    assert main(args) == 0
    res = json.loads(out.read_text())
    assert res["reference"] == 50 and set(res["counts"]) == {"50", "2"}
    ref, low = res["counts"]["50"], res["counts"]["2"]
    assert ref["same_outcome"] == ref["episodes"] == 2       # the reference against itself
    assert [e["seed"] for e in low["episodes_detail"]] == res["seeds"]
    assert low["same_outcome"] == sum(a["success"] == b["success"] for a, b in
                                      zip(ref["episodes_detail"], low["episodes_detail"]))
    assert not low["teacher_rule"]                           # 2 episodes are fewer than 100
    assert low["best_env_steps_per_s"] > 0 and "env_speedup" in low
    capsys.readouterr()
    assert main([*args[:-4], "--rounds", "0", "--json", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "50 iterations: kept from" in printed and "2 iterations: kept from" in printed


def test_the_env_is_built_at_each_count():
    env, teacher = m.build("trigger-lever", "sapien", 6)
    try:
        assert env.engine.solver_iterations == 6 and hasattr(teacher, "act")
    finally:
        env.close()


def test_block_insertion_measures_its_reference_controller():
    """Block insertion has no scripted teacher; its reference controller (the ProMP with the
    integral residual of ``resbench.bench.insertion_reference``) is what the rule runs: built at
    the count asked, it moves the block as ``experiments/scripted_residual.py``'s controller
    does, to the same end, step for step."""
    import importlib.util
    from pathlib import Path

    from resbench.bench.hand_task import teacher_episodes
    env, teacher = m.build("block-insertion", "sapien", 4)
    try:
        assert env.engine.solver_iterations == 4
        (ep,) = teacher_episodes(env, teacher, [1000])
        assert {"pos_error_mm", "lateral_mm", "depth_mm"} <= set(ep)
        path = Path(__file__).resolve().parents[2] / "experiments" / "scripted_residual.py"
        spec = importlib.util.spec_from_file_location("scripted_residual", path)
        exp = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(exp)
        _, info = exp.run_episode(env, teacher.nominal, 1000, 0.5, 60)
        assert bool(info["success"]) == ep["success"]
        assert float(info["lateral_mm"]) == ep["lateral_mm"]
    finally:
        env.close()
