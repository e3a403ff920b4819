"""``benchmark bench eval-speed``: a short real run (one episode, one worker) times both ways and
finds the batched outcomes identical to the serial ones."""

from __future__ import annotations

import json

from resbench.cli import main


def test_a_short_run_prints_a_line_and_writes_the_row(tmp_path, capsys):
    out = tmp_path / "eval.json"
    assert main(["bench", "eval-speed", "--tasks", "trigger-lever", "--engines", "pybullet",
                 "--episodes", "1", "--workers", "1", "--repeats", "1", "--json",
                 str(out)]) == 0
    [line] = capsys.readouterr().out.splitlines()
    assert line.startswith("trigger-lever pybullet: 1 episodes serial ")
    assert "batched over 1 workers x 1 envs" in line and "identical outcomes: True" in line
    [row] = json.loads(out.read_text())
    assert row["task"] == "trigger-lever" and row["backend"] == "pybullet"
    assert row["identical_outcomes"] is True and row["policy"] == "wobble"
    assert row["episodes"] == 1 and row["env_steps"] > 0
    assert row["speedup"] == row["serial_s"] / row["batched_s"]
    assert row["worker_startup_counted"] is True


def test_as_many_seeds_as_episodes_asked():
    """More than the protocol's 50 episodes run that many (the rates divide by them), and the
    first 50 are the protocol's evaluation set of root 100."""
    from resbench.bench.eval_speed import bench_seeds
    from resbench.protocol import Protocol
    assert len(bench_seeds(60)) == 60 == len(set(bench_seeds(60)))
    assert bench_seeds(60)[:50] == Protocol().eval_seeds(100)
    assert bench_seeds(3) == bench_seeds(60)[:3]
