"""run_cell and resolve_cell on the real task: records are complete, reproducible, and scored
under the protocol on the same episodes for every method."""

import dataclasses

import pytest

from resbench.cell import Cell, CellError, resolve_cell
from resbench.protocol import EVAL, Protocol, episode_seed
from resbench.results.records import validate_record
from resbench.runner import run_cell
from resbench.core.config import ConfigError

SHORT = {"task": {"episode_seconds": 1.0},
         "protocol": {"eval_episodes": 3, "curve_episodes": 2, "curve_every": 1}}
TINY_SAC = {"learning_starts": 5, "batch_size": 8, "net_arch": [16, 16], "demos": {"n": 5}}


def _strip(rec: dict) -> dict:
    """The record without its wall times (``wall_time_s``, ``created``, residual SAC's
    ``extra.time_split_s``)."""
    out = {k: v for k, v in rec.items() if k not in ("wall_time_s", "created")}
    out["extra"] = {k: v for k, v in out["extra"].items() if k != "time_split_s"}
    return out


def test_same_cell_gives_an_identical_record_up_to_wall_time():
    cell = Cell(task="block-insertion", method="residual-variance-gate", backend="pybullet",
                seed=3, train_episodes=2, overrides={**SHORT, "method": TINY_SAC})
    a, b = run_cell(cell), run_cell(cell)
    validate_record(a)
    assert _strip(a) == _strip(b)
    assert a["cell"]["task"] == "block-insertion-v1"          # the alias is resolved
    # curve: subset points at 0 and 1, the score (full set) at the budget 2
    assert [(p["train_episodes"], p["eval_episodes"]) for p in a["curve"]] == \
        [(0, 2), (1, 2), (2, 3)]
    assert a["spec"]["method"]["config"]["gate"] == "variance"
    assert a["code"]["versions"]["stable-baselines3"] and a["engine"]["version"]
    assert a["code"]["source_hash"] and "git_dirty" in a["code"]


def test_every_method_is_scored_on_the_same_held_out_episodes():
    promp = run_cell(Cell(task="block-insertion-v1", method="promp", backend="sapien", seed=0,
                          overrides={**SHORT, "method": {"demos": {"n": 5}}}))
    learner = run_cell(Cell(task="block-insertion-v1", method="residual-always",
                            backend="sapien", seed=0, train_episodes=1,
                            overrides={**SHORT, "method": TINY_SAC}))
    seeds = [episode_seed(EVAL, 0, i) for i in range(3)]
    assert [e["seed"] for e in promp["episodes"]] == seeds
    assert [e["seed"] for e in learner["episodes"]] == seeds
    assert promp["engine"] == {"name": "sapien", "version": "3.0.3"}
    e = promp["episodes"][0]
    assert set(e) == {"index", "seed", "success", "return", "length", "metrics"}
    # the task's own metrics, whatever they are, are carried through
    assert {"pos_error_mm", "ori_error_deg", "depth_mm", "lateral_mm"} <= set(e["metrics"])
    assert promp["success_rate"] == sum(x["success"] for x in promp["episodes"]) / 3
    assert promp["curve"] == [{"train_episodes": 0, "success_rate": promp["success_rate"],
                               "eval_episodes": 3, "mean_return": pytest.approx(
                                   sum(x["return"] for x in promp["episodes"]) / 3)}]


def test_resolution_covers_defaults_and_changes_with_them():
    rc = resolve_cell(Cell(task="block-insertion", method="promp", backend="pybullet", seed=0))
    assert rc.task["config"]["clearance"] == 0.002                  # a default, resolved
    assert rc.protocol == Protocol().to_dict() and rc.protocol["eval_episodes"] == 50
    other = dataclasses.replace(rc, task={**rc.task, "config": {**rc.task["config"],
                                                                 "clearance": 0.003}})
    assert other.cell.key == rc.cell.key                 # the same request, the same path...
    assert other.spec_hash != rc.spec_hash               # ...but another resolved spec


@pytest.mark.parametrize("cell,error,match", [
    (dict(method="promp", train_episodes=5), CellError, "does not train"),
    (dict(method="residual-always"), CellError, "--train-episodes N"),
    (dict(method="promp", seed=-1), CellError, r"seed -1 must be an integer in \[0, "),
    (dict(method="promp", overrides={"protocol": {"eval_episodes": 0}}), ConfigError,
     "protocol.eval_episodes = 0"),
    (dict(method="promp", overrides={"task": {"clearance": 0.5}}), ConfigError,
     r"clearance 0.5 m must be in \(0, 0.02\)"),
    (dict(method="promp", overrides={"env": {}}), ConfigError, "unknown override section"),
])
def test_resolve_cell_refuses_bad_cells(cell, error, match):
    with pytest.raises(error, match=match):
        resolve_cell(Cell(**{"task": "block-insertion", "backend": "pybullet", "seed": 0,
                             **cell}))


def test_the_env_factory_is_data():
    """The runner's env factory is an ``EnvSpec`` (the task class's entry point, the resolved
    config, engine), which env worker processes receive as JSON."""
    from resbench.runner import make_env_factory
    from resbench.tasks.env import EnvSpec
    rc = resolve_cell(Cell(task="block-insertion", method="promp", backend="pybullet", seed=0,
                           overrides={"task": {"gains": {"translational_stiffness": 250.0}}}))
    f = make_env_factory(rc)
    assert isinstance(f, EnvSpec) and f.entry_point == rc.task["spec"]["entry_point"]
    assert f.config == rc.task["config"] and f.config["gains"]["translational_stiffness"] == 250.0
    assert EnvSpec.from_json(f.to_json()) == f
