"""Solver iterations are part of a task's config: passed to the engine the env builds, 0 = the
engine's default (the same physics as before the field existed), bad values refused at
resolution, and at the default left out of a record's spec identity."""

from __future__ import annotations

import numpy as np
import pytest

from resbench.cell import Cell, CellError, resolve_cell, spec_identity
from resbench.cli import main
from resbench.core.config import ConfigError
from resbench.tasks.env import TaskEnv
from resbench.tasks.sim import make_engine

TASK = "write-on-paper-v1"


def rollout(backend: str, overrides: dict | None = None, steps: int = 6) -> np.ndarray:
    """The hand's joint positions after ``steps`` policy steps of a fixed action."""
    env = TaskEnv(TASK, backend, overrides=overrides)
    try:
        obs, _ = env.reset(seed=7)
        action = np.asarray(obs[list(env.task.hold_obs_indices)], dtype=np.float32)
        action[2] -= 0.05                                     # push the wrist down a little
        for _ in range(steps):
            obs, *_ = env.step(action)
        assert env.engine.solver_iterations == (env.task.solver_iterations_for(backend)
                                                or {"sapien": 20, "pybullet": 50}[backend])
        return np.asarray(obs)
    finally:
        env.close()


@pytest.mark.parametrize("backend,default", [("pybullet", 50), ("sapien", 20)])
def test_the_config_reaches_the_engine(backend, default):
    field = f"{backend}_solver_iterations"
    base = rollout(backend)
    assert np.array_equal(rollout(backend, {field: default}), base)   # 0 is the default
    assert not np.array_equal(rollout(backend, {field: 1}), base)     # and 1 is not


def test_the_engine_validates_its_iterations():
    with pytest.raises(ValueError, match="solver_iterations"):
        make_engine("pybullet", solver_iterations=0)
    engine = make_engine("pybullet", solver_iterations=9)
    try:
        assert engine.solver_iterations == 9
    finally:
        engine.close()


@pytest.mark.parametrize("value", [-1, 256, 2.5, True])
def test_bad_values_are_refused_when_the_cell_resolves(value):
    with pytest.raises((ConfigError, CellError, ValueError), match="solver_iterations"):
        resolve_cell(Cell(TASK, "bc-dart", "sapien", 0,
                          overrides={"task": {"sapien_solver_iterations": value}}))


def test_the_cli_refuses_a_bad_value_in_one_line(capsys, tmp_path):
    rc = main(["run", "block-insertion", "promp", "--backend", "pybullet", "--seeds", "0",
               "--set", "task.pybullet_solver_iterations=300", "--out", str(tmp_path)])
    err = capsys.readouterr().err
    assert rc == 2 and "pybullet_solver_iterations" in err and len(err.strip().splitlines()) == 1
    assert not any(tmp_path.iterdir())


def test_the_default_keeps_the_identity_of_records_made_before_the_field():
    rc = resolve_cell(Cell(TASK, "bc-dart", "sapien", 0))
    before = {**rc.spec, "task": {**rc.task, "config": {
        k: v for k, v in rc.task["config"].items()
        if k not in ("sapien_solver_iterations", "pybullet_solver_iterations")}}}
    assert spec_identity(before) == rc.spec_id
    changed = resolve_cell(Cell(TASK, "bc-dart", "sapien", 0,
                                overrides={"task": {"sapien_solver_iterations": 4}}))
    assert changed.spec_id != rc.spec_id
