"""``benchmark study``: a study's arms run as resumable sweeps, and its table scores each arm
(IQM + CI of the study's score across seeds, P(improvement) against its baseline arm) beside the
published numbers; every registered study resolves against the real registries."""

from __future__ import annotations

import json

import pytest

from fake_cells import fake_resolver
from resbench import studies
from resbench.cell import Cell, resolve_cell
from resbench.cli import main
from resbench.sweeps.executors import LocalExecutor

STUDY = studies.Study(
    "toy", "A toy study", published_finding="b beats a",
    arms=(studies.Arm("a", "t", "m", {"level": 0.2}, published=0.3),
          studies.Arm("b 2", "t", "m", {"level": 0.8}, published=0.9)),
    baseline="a", seeds=(0, 1, 2), budget_steps=40)


def run(tmp_path):
    return studies.run_study(STUDY, "pybullet", tmp_path, LocalExecutor(2),
                             cell_fn="fake_cells:scored_cell", resolver=fake_resolver,
                             resolve_task=lambda t: t, episode_steps=lambda t: 10)


def test_a_study_runs_its_arms_resumably_and_scores_them(tmp_path):
    timing = run(tmp_path)
    assert {a: t["ran"] for a, t in timing["arms"].items()} == {"a": 3, "b 2": 3}
    assert all(t["train_episodes"] == 4 for t in timing["arms"].values())   # 40 steps / 10
    assert json.loads((tmp_path / "toy" / "timing-pybullet.json").read_text())["budget_steps"] == 40
    again = run(tmp_path)
    assert {a: t["ran"] for a, t in again["arms"].items()} == {"a": 0, "b 2": 0}

    rows, notes = studies.study_table(STUDY, "pybullet", tmp_path)
    assert [r["arm"] for r in rows] == ["a", "b 2"] and notes == []
    a, b = rows
    assert a["per_seed"] == pytest.approx([0.20, 0.21, 0.22])     # the study's score, per seed
    assert a["ci_low"] <= a["iqm"] <= a["ci_high"]
    assert b["poi"] == 1.0 and b["poi_ci_low"] == 1.0             # every seed of b beats a's
    assert a["env_steps"] == 40 and b["published"] == 0.9
    assert studies.study_table(STUDY, "sapien", tmp_path)[0] == []

    root, md = studies.write_outputs(STUDY, "pybullet", tmp_path)
    assert "| b 2 | pybullet | 3 | 40 | 0.81 [0.80, 0.82]" in md and "90.0 %" in md
    for name in ("table-pybullet.md", "table-pybullet.json", "table-pybullet.csv",
                 "toy-pybullet.png"):
        assert (root / name).stat().st_size > 0


def test_failed_cells_are_left_out_and_said(tmp_path):
    bad = studies.Study("bad", "x", published_finding="-",
                        arms=(studies.Arm("fine", "t", "ok"), studies.Arm("boom", "t", "raise")),
                        seeds=(0,), budget_steps=10)
    studies.run_study(bad, "pybullet", tmp_path, LocalExecutor(1),
                      cell_fn="fake_cells:by_method", resolver=fake_resolver,
                      resolve_task=lambda t: t, episode_steps=lambda t: 10)
    rows, notes = studies.study_table(bad, "pybullet", tmp_path)
    assert [r["arm"] for r in rows] == ["fine"]
    assert notes[0].startswith("boom: left out") and "fake failure" in notes[0]
    assert notes[1:] == ["boom: no records on pybullet"]


@pytest.mark.parametrize("name", sorted(studies.STUDIES))
def test_every_registered_study_resolves_with_the_real_registries(name):
    study = studies.STUDIES[name]
    assert study.baseline is None or study.arm(study.baseline)
    for arm in study.arms:
        spec = studies.arm_sweep(study, arm, "sapien", study.seeds, study.budget_steps)
        rc = resolve_cell(Cell(task=arm.task, method=arm.method, backend="sapien", seed=0,
                               train_episodes=spec.train_episodes,
                               overrides=dict(spec.overrides)))
        assert rc.method["name"] == arm.method
        T = studies._episode_steps(arm.task)
        assert spec.train_episodes * T >= study.budget_steps > (spec.train_episodes - 1) * T


def test_cli_lists_studies_and_refuses_unknown_ones(capsys):
    assert main(["study", "list"]) == 0
    out = capsys.readouterr().out
    assert "uncertainty:" in out and "noise 0.005" in out
    assert main(["study", "uncertanity", "--backend", "sapien"]) == 2
    assert "Did you mean uncertainty" in capsys.readouterr().err
    assert main(["study", "uncertainty"]) == 2
