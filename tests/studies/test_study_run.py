"""Running a study (``resbench.studies.run``): its arms run as resumable sweeps in one pool,
seed by seed, the learners before the fixed methods; a cell another study has already run is
shared, not trained again."""

from __future__ import annotations

import dataclasses
import json
import shutil

import pytest

import resbench.sweeps.run as sweep_run
from fake_cells import fake_resolver
from resbench import studies
from resbench.results.records import iter_records, write_json_atomic
from resbench.results.tables import load_cells
from resbench.sweeps.executors import LocalExecutor
from study_helpers import FAKE, STUDY, run


def test_a_study_runs_its_arms_resumably_and_scores_them(tmp_path):
    timing = run(tmp_path)
    assert [(t["arms"], t["cells"], t["train_episodes"]) for t in timing["sweeps"]] == [
        (["a"], 3, 4), (["b 2"], 3, 4)]                               # 40 steps / 10 per episode
    assert (timing["cells"], timing["ran"], timing["skipped"]) == (6, 6, 0)
    assert json.loads((tmp_path / "toy" / "timing-pybullet.json").read_text())["budget_steps"] == 40
    again = run(tmp_path)
    assert (again["ran"], again["skipped"]) == (0, 6)

    rows, notes = studies.study_table(STUDY, "pybullet", tmp_path)
    assert [r["arm"] for r in rows] == ["a", "b 2"] and notes == []
    a, b = rows
    assert a["per_seed"] == pytest.approx([0.20, 0.21, 0.22])     # the study's score, per seed
    assert a["ci_low"] <= a["iqm"] <= a["ci_high"]
    assert b["poi"] == 1.0 and b["poi_ci_low"] == 1.0             # every seed of b beats a's
    assert a["env_steps"] == 40 and b["published"] == 0.9         # the number, not its source
    # the training success per part of the run, the mean over the 3 seeds
    assert [(p["env_steps"], p["seeds"]) for p in a["train_curve"]] == [(20, 3), (40, 3)]
    assert [p["success_rate"] for p in a["train_curve"]] == pytest.approx([0.2, 0.3])
    assert studies.study_table(STUDY, "sapien", tmp_path)[0] == []

    root, md = studies.write_outputs(STUDY, "pybullet", tmp_path)
    assert "| b 2 | pybullet | 3 | 40 | 0.81 [0.80, 0.82]" in md and "90.0 %" in md
    for name in ("table-pybullet.md", "table-pybullet.json", "table-pybullet.csv",
                 "toy-pybullet.png"):
        assert (root / name).stat().st_size > 0
    with_prior = [dict(r, prior_mean=0.1 + 0.1 * k) for k, r in enumerate(rows)]
    assert studies.plot_study(STUDY, with_prior, tmp_path / "p.png").stat().st_size > 0
    run(tmp_path, backend="sapien", write_timing=False)      # a partial run (the transfer's)
    assert not (tmp_path / "toy" / "timing-sapien.json").exists()


def test_all_arms_share_one_pool_seed_by_seed(tmp_path, monkeypatch):
    asked = []
    real = sweep_run.run_cells

    def spy(cells, *a, **kw):
        asked.append([(rc.cell.seed, rc.cell.overrides["method"]["level"]) for rc in cells])
        return real(cells, *a, **kw)

    monkeypatch.setattr(sweep_run, "run_cells", spy)
    run(tmp_path)
    assert asked == [[(0, 0.2), (0, 0.8), (1, 0.2), (1, 0.8), (2, 0.2), (2, 0.8)]]


def test_the_learners_run_seed_by_seed_before_every_fixed_method(tmp_path, monkeypatch):
    """A fixed method (``learns`` false: it only scores) listed first still runs after every
    learner's cells, so the study does not end on a long learner run beside an idle worker."""
    asked = []
    real = sweep_run.run_cells

    def spy(cells, *a, **kw):
        asked.append([(rc.cell.seed, rc.cell.method) for rc in cells])
        return real(cells, *a, **kw)

    def resolver(cell, task_config=None):
        rc = fake_resolver(cell, task_config)
        return dataclasses.replace(rc, method={**rc.method, "learns": cell.method != "fixed"})

    study = studies.Study(
        "order", "x", finding="-",
        arms=(studies.Arm("f", "t", "fixed", {"level": 0.1}),
              studies.Arm("a", "t", "m", {"level": 0.2}),
              studies.Arm("b", "t", "n", {"level": 0.8})),
        baseline="f", seeds=(0, 1), budget_steps=40)
    monkeypatch.setattr(sweep_run, "run_cells", spy)
    run(tmp_path, study, workers=1, resolver=resolver)
    assert asked == [[(0, "m"), (0, "n"), (1, "m"), (1, "n"), (0, "fixed"), (1, "fixed")]]


def test_failed_cells_are_left_out_and_said(tmp_path):
    bad = studies.Study("bad", "x", finding="-",
                        arms=(studies.Arm("fine", "t", "ok"), studies.Arm("boom", "t", "raise")),
                        seeds=(0,), budget_steps=10)
    run(tmp_path, bad, workers=1, cell_fn="fake_cells:by_method")
    rows, notes = studies.study_table(bad, "pybullet", tmp_path)
    assert [r["arm"] for r in rows] == ["fine"]
    assert notes[0].startswith("left out") and "fake failure" in notes[0]
    assert notes[1:] == ["boom: no records on pybullet"]


def _defaulting_resolver(cell, task_config=None):
    """``fake_resolver``, but the method override ``epochs = 150`` is the default: dropped from
    the resolved config, as the real resolver's defaults make two requests one spec."""
    rc = fake_resolver(cell, task_config)
    cfg = {k: v for k, v in rc.method["config"].items() if not (k == "epochs" and v == 150)}
    return dataclasses.replace(rc, method={**rc.method, "config": cfg})


SOURCE = studies.Study("src", "Source", finding="-", seeds=(0, 1, 2), budget_steps=40,
                       arms=(studies.Arm("x", "t", "m", {"level": 0.2}),))
SHARER = studies.Study("dst", "Sharer", finding="-", seeds=(0, 1, 2), budget_steps=40,
                       arms=(studies.Arm("same", "t", "m", {"level": 0.2, "epochs": 150}),
                             studies.Arm("other", "t", "m", {"level": 0.5})), baseline="same")


def _run(study, tmp_path, **kw):
    return studies.run_study(study, "pybullet", tmp_path, LocalExecutor(1),
                             **{**FAKE, "resolver": _defaulting_resolver, **kw})


def test_a_cell_already_run_by_another_study_is_shared_not_trained_again(tmp_path):
    _run(SOURCE, tmp_path)
    src_recs = {r["cell"]["seed"]: r for r in load_cells(tmp_path / "src")[0]}
    # the source study scored its checkpoints: the sharer takes those scores
    ck = tmp_path / "src-checkpoint-evals"
    ck.mkdir()
    (ck / "scores-pybullet.json").write_text(json.dumps({"records": {
        studies.record_key(r): {"iterations": [1, 2], "success": [0.5, 0.7], "score": 0.6,
                                "eval_records": [None, None], "prior_eval_record": None,
                                "prior_success": 0.1 * s, "record_created": r["created"]}
        for s, r in src_recs.items()}}))
    timing = _run(SHARER, tmp_path)
    assert (timing["cells"], timing["ran"], len(timing["shared"])) == (6, 3, 3)
    assert all(s["from"].startswith("src/") for s in timing["shared"])
    recs, _ = load_cells(tmp_path / "dst")
    same = studies.arm_records(SHARER.arm("same"), "pybullet", recs)
    assert [r["cell"]["seed"] for r in same] == [0, 1, 2]
    for r in same:                          # the source's outcomes, under this study's request
        src = src_recs[r["cell"]["seed"]]
        assert r["episodes"] == src["episodes"] and r["spec_hash"] == src["spec_hash"]
        assert r["cell"]["overrides"] == {"method": {"level": 0.2, "epochs": 150}}
        assert r["extra"]["shared_from"]["cell"] == src["cell"]
    assert all("shared_from" not in r["extra"]
               for r in studies.arm_records(SHARER.arm("other"), "pybullet", recs))
    assert _run(SHARER, tmp_path)["shared"] == []              # resumes: nothing left to share
    studies.score_checkpoints(SHARER, "pybullet", tmp_path)
    rows, notes = studies.study_table(SHARER, "pybullet", tmp_path)
    assert rows[0]["per_seed"] == [0.6, 0.6, 0.6]               # the source's checkpoint scores
    assert rows[0]["prior_mean"] == pytest.approx(0.1)
    assert rows[1]["per_seed"] == pytest.approx([0.5, 0.51, 0.52])   # its own runs' scores
    assert any(n.startswith("same: 3 of 3 runs shared with study src") for n in notes)


def test_records_of_other_code_are_shared_only_with_reuse_stale(tmp_path):
    _run(SOURCE, tmp_path)
    for path, rec in iter_records(tmp_path / "src"):
        rec["code"] = {**rec["code"], "source_hash": "0" * 12}
        write_json_atomic(path, rec)
    shutil.copytree(tmp_path / "src", tmp_path / "b" / "src")
    assert _run(SHARER, tmp_path, reuse_stale=False)["ran"] == 6
    assert len(_run(SHARER, tmp_path / "b", reuse_stale=True)["shared"]) == 3
