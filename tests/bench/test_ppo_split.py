"""``benchmark bench ppo-cost --split`` on the toy task: every part measured inside its phase,
none negative beyond timer noise, the wrappers gone afterwards, and the floor's arithmetic."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tasks"))
import toy_reach  # noqa: E402

from resbench.bench import ppo_split as m  # noqa: E402
from resbench.tasks.env import TaskEnv  # noqa: E402

BC = {"hidden_sizes": [16], "epochs": 5, "batch_size": 32}
PPO = {"prior": {"demos": 6, "bc": BC, "relative": False}, "residual_scale": [0.1],
       "envs_per_worker": 4, "num_steps_per_env": 10, "hidden_dims": [32, 32],
       "checkpoint_interval_steps": 40}


def test_a_toy_run_is_split_into_its_parts_and_the_classes_are_restored(tmp_path, monkeypatch):
    monkeypatch.setenv("RESBENCH_CACHE", str(tmp_path / "cache"))
    step = TaskEnv.step
    with toy_reach.toy_reach_registered():
        r = m.measure("toy-reach", "pybullet", 120, 0, tmp_path, {
            "method": PPO, "protocol": {"eval_episodes": 3, "curve_episodes": 2,
                                        "curve_every": 2}})
    assert TaskEnv.step is step                       # the timers are removed
    p = r["parts_s"]
    assert set(p) == set(m.PARTS) and r["env_steps"] == 120
    for k in ("physics", "policy_inference", "ppo_update", "prior_and_sigma", "evaluations",
              "setup"):
        assert p[k] > 0, k
    assert p["env_overhead"] > 0                      # the task's Python around the physics
    assert p["other"] > -0.05                         # a remainder: timer noise at most
    f = m.floor_s(p, cores=2)
    assert f["physics_only_s"] == pytest.approx(p["physics"] / 2)
    assert f["overlapped_main_s"] <= f["serial_main_s"]
    assert any("physics" in line for line in m.lines(r))


def test_the_floor_arithmetic():
    parts = {"physics": 100.0, "env_overhead": 20.0, "prior_and_sigma": 5.0,
             "policy_inference": 5.0, "ppo_update": 30.0, "other": 10.0, "evaluations": 40.0,
             "setup": 7.0}
    f = m.floor_s(parts, cores=2)
    assert f == {"serial_main_s": 60 + 50 + 20, "overlapped_main_s": 60 + 20,
                 "physics_only_s": 50.0}
