"""The task-config fields the robustness study's perturbations need (observation noise on every
task, the hand tasks' finger-drive scale): at their default the task runs as before the field
existed (same spec identity, the sealed records' episodes reproduced bit for bit); at another
value the observation or the plant really changes."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from resbench.cell import NEUTRAL_TASK_FIELDS, Cell, resolve_cell, spec_identity
from resbench.core.config import ConfigError
from resbench.tasks.env import TaskEnv, make_task_config
from resbench.tasks.observation_noise import PositionNoise

ROOT = Path(__file__).resolve().parents[2]
SEALED = ROOT / "results" / "fingerprint_check"
NEW = ("object_position_noise", "finger_drive_scale")
HANDS = ("write-on-paper-v1", "trigger-lever-v1", "test-tube-rack-v1")
HOLD = np.array([0.0, 0.0, 0.1, 1.0, 0.0, 0.0, 0.0], dtype=np.float32)
"""A block-insertion action: the tip 10 cm above the hole's mouth, pointing down."""


@pytest.mark.parametrize("task,method", [("block-insertion-v1", "promp"),
                                         *((t, "bc-dart") for t in HANDS)])
def test_the_defaults_keep_the_identity_of_records_made_before_the_fields(task, method):
    rc = resolve_cell(Cell(task, method, "sapien", 0))
    config = rc.task["config"]
    assert {k for k in NEW if k in config} and all(
        config[k] == NEUTRAL_TASK_FIELDS[k] for k in NEW if k in config)
    before = {**rc.spec, "task": {**rc.task, "config": {
        k: v for k, v in config.items() if k not in NEW}}}
    assert spec_identity(before) == rc.spec_id
    noisy = resolve_cell(Cell(task, method, "sapien", 0,
                              overrides={"task": {"object_position_noise": 0.001}}))
    assert noisy.spec_id != rc.spec_id


@pytest.mark.parametrize("path", sorted(SEALED.glob("*/*/*/*.json")), ids=lambda p: p.parent.name
                         + "/" + p.parent.parent.name + "/" + p.parent.parent.parent.name)
def test_the_sealed_records_keep_their_task_identity(path):
    """The task block of each sealed record (made before the fields existed) has today's
    identity (as ``leaderboard verify`` compares a task)."""
    rec = json.loads(path.read_text())
    now = resolve_cell(Cell.from_dict(rec["cell"]))
    assert spec_identity({"task": rec["spec"]["task"]}) == spec_identity({"task": now.task})


@pytest.mark.parametrize("backend", ["pybullet", "sapien"])
def test_block_insertion_at_the_defaults_reproduces_a_sealed_record_bit_for_bit(backend):
    """The sealed promp record (made before the fields existed): its first episode run again
    on today's code, with the default config, gives the same return and metrics exactly."""
    from resbench.runner import run_cell
    (path,) = (SEALED / "block-insertion-v1" / "promp" / backend).glob("*.json")
    rec = json.loads(path.read_text())
    cell = Cell.from_dict(rec["cell"])
    cell = Cell(cell.task, cell.method, cell.backend, cell.seed,
                overrides={"protocol": {"eval_episodes": 1, "curve_episodes": 1}})
    now = run_cell(resolve_cell(cell))
    assert now["episodes"][0] == rec["episodes"][0]


@pytest.mark.parametrize("backend", ["pybullet", "sapien"])
def test_block_position_noise_changes_only_the_observed_position_reproducibly(backend):
    exact = TaskEnv("block-insertion", backend)
    noisy = TaskEnv("block-insertion", backend, overrides={"object_position_noise": 0.003})
    again = TaskEnv("block-insertion", backend, overrides={"object_position_noise": 0.003})
    try:
        diffs = []
        for env_pair in ((exact, noisy, again),):
            outs = [e.reset(seed=11)[0] for e in env_pair]
            for _ in range(8):
                diffs.append(outs[1][:3] - outs[0][:3])
                assert np.array_equal(outs[1][3:], outs[0][3:])     # the rest is exact
                assert np.array_equal(outs[1], outs[2])               # same seed, same noise
                steps = [e.step(HOLD) for e in env_pair]
                # the plant is the same: the true metrics agree exactly
                assert steps[0][4]["pos_error_mm"] == steps[1][4]["pos_error_mm"]
                outs = [s[0] for s in steps]
        d = np.array(diffs)
        assert np.all(np.abs(d) > 0) and 0.0015 < d.std() < 0.006
        other = noisy.reset(seed=12)[0][:3] - exact.reset(seed=12)[0][:3]
        assert not np.allclose(other, d[0])                           # another seed, other noise
    finally:
        for e in (exact, noisy, again):
            e.close()


def test_the_noise_stream_is_spawned_and_draws_nothing_at_zero():
    rng = np.random.default_rng(3)
    state = rng.bit_generator.state
    off = PositionNoise(0.0)
    off.start(rng)
    p = np.array([1.0, 2.0, 3.0])
    assert off.apply(p) is p and rng.bit_generator.state == state
    on = PositionNoise(0.01)
    on.start(rng)
    assert rng.bit_generator.state == state            # spawning draws nothing from rng
    a = on.apply(p)
    on.start(np.random.default_rng(3))
    assert np.array_equal(on.apply(p), a) and not np.array_equal(a, p)
    with pytest.raises(RuntimeError, match="start"):
        PositionNoise(0.01).apply(p)


@pytest.mark.parametrize("task", HANDS)
def test_hand_object_noise_changes_the_observation_not_the_plant(task):
    exact = TaskEnv(task, "pybullet")
    noisy = TaskEnv(task, "pybullet", overrides={"object_position_noise": 0.003})
    try:
        a, b = exact.reset(seed=4)[0], noisy.reset(seed=4)[0]
        n = 2 * exact.task.robot.n_joints
        assert np.array_equal(a[:n], b[:n])                  # the hand's own joints: exact
        assert not np.array_equal(a[n:], b[n:])              # the object's entries: noisy
        act = exact.task.robot.rest_action(a[:6])
        sa, sb = exact.step(act), noisy.step(act)
        assert np.array_equal(sa[0][:n], sb[0][:n]) and sa[1] == sb[1]   # same plant, reward
    finally:
        exact.close()
        noisy.close()


@pytest.mark.parametrize("backend", ["pybullet", "sapien"])
def test_the_finger_drive_scale_changes_how_the_fingers_move(backend):
    task = "write-on-paper-v1"
    envs = [TaskEnv(task, backend, overrides={"finger_drive_scale": s}) for s in (1.0, 0.5)]
    try:
        robot = envs[0].task.robot
        kp = [e.task.robot._kp for e in envs]
        assert np.array_equal(kp[1][:6], kp[0][:6]) and np.allclose(kp[1][6:], 0.5 * kp[0][6:])
        obs = [e.reset(seed=2)[0] for e in envs]
        act = robot.rest_action(obs[0][:6])
        act[6:] = 0.5 * (envs[0].action_space.low[6:] + envs[0].action_space.high[6:])
        for _ in range(3):
            obs = [e.step(act)[0] for e in envs]
        fingers = slice(6, robot.n_joints)
        assert np.max(np.abs(obs[1][fingers] - obs[0][fingers])) > 1e-3
    finally:
        for e in envs:
            e.close()


@pytest.mark.parametrize("task,field,value", [
    ("block-insertion-v1", "object_position_noise", -0.001),
    ("write-on-paper-v1", "object_position_noise", float("nan")),
    ("trigger-lever-v1", "finger_drive_scale", 0.0),
    ("test-tube-rack-v1", "finger_drive_scale", -1.0)])
def test_bad_values_are_refused_naming_the_field(task, field, value):
    with pytest.raises((ConfigError, ValueError), match=field):
        make_task_config(task, {field: value})


@pytest.mark.parametrize("path", sorted(SEALED.glob("*/*/*/*.json")), ids=lambda p: p.parent.name
                         + "/" + p.parent.parent.name + "/" + p.parent.parent.parent.name)
def test_the_sealed_records_keep_their_whole_spec_identity(path):
    """Every field added since the sealed records were made (task perturbations, residual
    PPO's warm-up) is neutral at its default: each record's whole resolved spec — task, method,
    protocol — has today's identity, so no record goes stale by a new option alone."""
    rec = json.loads(path.read_text())
    assert spec_identity(rec["spec"]) == resolve_cell(Cell.from_dict(rec["cell"])).spec_id
