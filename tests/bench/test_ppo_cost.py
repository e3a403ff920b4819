"""``benchmark bench ppo-cost``'s arithmetic, from a record written out by hand (a real run takes
minutes), and its JSON lines appended atomically."""

from __future__ import annotations

import json

import pytest

from resbench.bench.ppo_cost import append_json_line, cost_of, header, line, project

RECORD = {"success_rate": 0.5, "curve": [{}, {}, {}],                  # 3 curve points
          "extra": {"checkpoints": [{}, {}], "wall_time_s": 100.0, "sim_time_s": 60.0,
                    "learn_time_s": 20.0, "eval_time_s": 10.0, "env_steps": 20_000,
                    "env_steps_per_s": 250.0}}
CONFIG = {"max_curve_points": 10, "score_checkpoints": 5}
PROTOCOL = {"curve_episodes": 10, "eval_episodes": 50}


def test_cost_of_a_record():
    r = cost_of(RECORD, CONFIG, PROTOCOL, total=115.0, task="t", engine="e", workers=2,
                episode_steps=300)
    # 3 curve points and 2 checkpoints on 10 episodes each, then the 50-episode score: 100
    # evaluated episodes in 10 s of curve/checkpoint evaluation + 115 - 100 = 15 s final score
    assert r["eval_time_s"] == 25.0 and r["eval_s_per_episode"] == 0.25
    assert r["setup_s"] == 100.0 - 60.0 - 20.0 - 10.0
    assert r["sim_share"] == 60.0 / 80.0
    assert (r["task"], r["engine"], r["workers"], r["episode_steps"]) == ("t", "e", 2, 300)
    assert r["env_steps_per_s"] == 250.0 and r["total_s"] == 115.0 and r["success_rate"] == 0.5
    assert (r["max_curve_points"], r["score_checkpoints"], r["curve_episodes"],
            r["eval_episodes"]) == (10, 5, 10, 50)


def test_projection_and_the_printed_row():
    r = cost_of(RECORD, CONFIG, PROTOCOL, 115.0, "t", "e", 2, 300)
    pr = project(r, 200_000)
    # 200k steps at 250 steps/s; (10 curve points + 5 checkpoints) x 10 + 50 = 200 episodes
    assert pr == {"train_s": 800.0, "eval_s": 50.0, "total_s": 850.0}
    r["projection"] = pr
    assert header(20_000, 200_000)[0].endswith("| measured run (20k) | projected 200k run "
                                               "(train + eval) |")
    assert line(r) == "| t | e | 2 | 250 | 75% / 25% | 0.25 | 1.9 min | 14.2 min (13.3 + 0.8) |"


def test_json_lines_are_appended(tmp_path):
    path = tmp_path / "cost.jsonl"
    append_json_line(path, {"a": 1})
    append_json_line(path, {"b": [2.5]})
    assert path.read_text() == '{"a": 1}\n{"b": [2.5]}\n'
    assert [json.loads(s) for s in path.read_text().splitlines()] == [{"a": 1}, {"b": [2.5]}]
    assert [p.name for p in tmp_path.iterdir()] == ["cost.jsonl"]


def test_a_failed_append_leaves_the_file_as_it_was(tmp_path):
    path = tmp_path / "cost.jsonl"
    append_json_line(path, {"a": 1})
    with pytest.raises(TypeError):
        append_json_line(path, {"b": object()})
    assert path.read_text() == '{"a": 1}\n' and [p.name for p in tmp_path.iterdir()] == \
        ["cost.jsonl"]
