"""``benchmark bench env-speed``: its like-for-like reference (replaying the torques the env's
1 kHz controller sent, by the engine's own calls, steps the scene along the env's own trajectory,
so the env / replay ratio compares the same physics), and a short real run through the CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest

from resbench.bench import env_speed as bench
from resbench.cli import main
from resbench.tasks.env import TaskEnv
from resbench.tasks.sim import ENGINES


@pytest.mark.parametrize("backend", ENGINES)
def test_replay_follows_the_env_trajectory(backend):
    env = TaskEnv("block-insertion", backend)
    try:
        actions = bench.episode_actions(env, "demo", 5)
        assert not np.allclose(actions[0], actions[-1])      # the demo moves the set-point
        sent = bench.record_torques(env, lambda: [env.step(a) for a in actions])
        assert len(sent) == 5 * env.task.control_substeps
        name = env.task.robot.name
        q_env, qd_env = env.engine.get_joint_state(name)
        replay = bench.replay_loop(env, sent)
        env.reset(seed=0)
        replay()
        q, qd = env.engine.get_joint_state(name)
        np.testing.assert_array_equal(q, q_env)
        np.testing.assert_array_equal(qd, qd_env)
        # reading the state each step (the replay_read reference) leaves the physics as it is
        env.reset(seed=0)
        bench.replay_loop(env, sent, read=True)()
        q, qd = env.engine.get_joint_state(name)
        np.testing.assert_array_equal(q, q_env)
        np.testing.assert_array_equal(qd, qd_env)
        # and the held torque, the older reference, does not follow it (the arm falls)
        env.reset(seed=0)
        env.task.control(env.engine)
        env.engine.step(len(sent))
        assert np.abs(env.engine.get_joint_state(name)[0] - q_env).max() > 1e-3
    finally:
        env.close()


def test_a_short_run_prints_the_table_and_writes_the_rows(tmp_path, capsys):
    out = tmp_path / "speed.json"
    assert main(["bench", "env-speed", "--engines", "pybullet", "--seconds", "0.2",
                 "--repeats", "1", "--no-maniskill", "--json", str(out)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == "motion demo, 0.2 simulated s per block, 1 rounds"
    assert lines[1].startswith("| engine | env sim-s / wall-s |") and lines[3].startswith(
        "| pybullet | ")
    [row] = json.loads(out.read_text())
    assert row["engine"] == "pybullet" and row["motion"] == "demo" and row["rounds"] == 1
    assert row["sim_s"] == pytest.approx(0.2)            # 2 policy steps of 100 physics steps
    # one round: the paired median is the round's ratio, and the replay is the env's trajectory
    assert row["ratio_replay"] == row["ratio_replay_min"] == row["ratio_replay_max"] > 0
    assert row["replay_max_joint_state_difference"] == 0.0
    assert [p.name for p in tmp_path.iterdir()] == ["speed.json"]   # no temp file left


def test_table_rows_of_each_kind():
    row = {"engine": "e", "env_sim_per_wall": 1.0, "raw_sim_per_wall": 2.0, "ratio": 0.5,
           "ratio_min": 0.4, "ratio_max": 0.6, "ratio_best": 0.45, "ratio_replay": 0.8,
           "ratio_replay_min": 0.7, "ratio_replay_max": 0.9, "env_us_per_physics_step": 40.0,
           "raw_us_per_physics_step": 20.0, "replay_us_per_physics_step": 30.0,
           "ratio_replay_read": 0.75, "ratio_replay_read_min": 0.74,
           "ratio_replay_read_max": 0.76, "replay_read_us_per_physics_step": 31.0}
    ms = {"engine": "m", "env_sim_per_wall": 3.0, "sim_freq": 100, "control_freq": 20}
    lines = bench.table([row, ms, {"engine": "x", "error": "boom"}], "hold", 6.0, 3)
    assert lines[0] == "motion hold, 6 simulated s per block, 3 rounds"
    assert lines[3] == ("| e | 1.00 | 2.00 | 50% [40, 60] | 45% | 80% [70, 90] | 40 | 20 | 30 "
                        "| 75% [74, 76] | 31 |")
    assert lines[4] == "| m (100 Hz physics, 20 Hz control) | 3.00 | | | | | | | | | |"
    assert lines[5] == "| x | error: boom | | | | | | | | | |"
    b = {"engine": "e", "us": {"state": 1.25, "step": 20.0, "policy_step.observe": 40.4,
                               "policy_step.reward": 9.6}}
    assert bench.breakdown_line(b) == ("e, µs per 1 kHz step: state 1.2, step 20.0; per policy "
                                       "step (10 Hz): observe 40, reward 10 (total 50)")
