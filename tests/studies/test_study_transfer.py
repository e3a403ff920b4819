"""The transfer study's run and table hooks (``resbench.studies.analyses.transfer``)."""

from __future__ import annotations

import json

import pytest

from fake_cells import fake_resolver, make_record
from resbench import studies
from resbench.cell import Cell
from resbench.results.records import record_path, write_json_atomic
from resbench.studies import scoring
from resbench.studies.analyses import transfer

TRANSFER = studies.get_study("transfer")


def test_transfer_table_puts_each_engine_pair_in_its_cell(tmp_path):
    for seed in (0, 1, 2):
        for train in ("pybullet", "sapien"):
            other = "sapien" if train == "pybullet" else "pybullet"
            own = fake_resolver(Cell(task="block-insertion-v1",
                                     method="residual-variance-gate", backend=train, seed=seed,
                                     train_episodes=50))
            write_json_atomic(record_path(tmp_path / "block-insertion", own.cell),
                              make_record(own))
            cross = fake_resolver(Cell(task="block-insertion-v1",
                                       method=f"residual-variance-gate@{train}", backend=other,
                                       seed=seed, train_episodes=0))
            write_json_atomic(record_path(tmp_path / "transfer", cross.cell), make_record(cross))
    rows, md = studies.transfer_table(TRANSFER, tmp_path)
    assert {(r["train"], r["eval"]) for r in rows} == {
        (a, b) for a in ("pybullet", "sapien") for b in ("pybullet", "sapien")}
    assert all(r["method"] == "residual-variance-gate" and r["seeds"] == [0, 1, 2] for r in rows)
    assert "**residual-variance-gate**" in md and "| sapien | " in md
    assert "residual-distance-gate" not in md          # no records: no table
    req = studies.StudyRequest(backend=None, out=tmp_path)
    assert transfer.table_hook(TRANSFER, req) == (md, None)
    assert (tmp_path / "transfer" / "table.md").read_text() == md
    assert json.loads((tmp_path / "transfer" / "table.json").read_text()) == \
        json.loads(json.dumps(rows))


def test_the_table_without_records_says_what_to_run(tmp_path):
    with pytest.raises(studies.MissingRecords, match=r"run `benchmark study transfer --backend "
                       r"B --out .*` \(or the block-insertion study\) first"):
        transfer.table_hook(TRANSFER, studies.StudyRequest(backend=None, out=tmp_path))


def test_transfer_scores_each_trained_policy_on_the_other_engine(tmp_path, monkeypatch):
    """``run_transfer``'s orchestration, with training and scoring faked: every trained gate
    policy of the asked seeds is queued once, on the engine it was not trained on; one direction
    trains on its engine only and keeps its own timing file; a record without a saved policy is
    a clear error."""
    trained, queued = [], []

    def fake_study(study, backend, out, executor, *, seeds, write_timing, **kw):
        assert [a.method for a in study.arms] == list(studies.TRANSFER_METHODS)
        assert study.name == "block-insertion"        # the runs are that study's cells
        assert not write_timing                       # the block-insertion study's timing stays
        trained.append(backend)
        for arm in study.arms:
            for seed in (0, 1, 2):                    # the study has more seeds than asked for
                rc = fake_resolver(Cell(task="block-insertion-v1", method=arm.method,
                                        backend=backend, seed=seed, train_episodes=50))
                rec = make_record(rc)
                rec["extra"]["checkpoint"] = f"policies/{arm.method}/{backend}/{seed}"
                write_json_atomic(record_path(tmp_path / study.name, rc.cell), rec)
        return {"wall_s": 1.0}

    def fake_queue(policy_dir, task, backend, seed, name, dest, jobs):
        queued.append((policy_dir, backend, seed))
        jobs.append((policy_dir, task, backend, seed, name, dest / f"{len(queued)}.json"))

    def fake_eval(policy_dir, task, backend, seed, name=None, env_workers=0):
        return {"policy": policy_dir, "backend": backend, "seed": seed}

    monkeypatch.setattr(transfer, "run_study", fake_study)
    monkeypatch.setattr(transfer, "queue_eval", fake_queue)
    monkeypatch.setattr(scoring, "eval_one", fake_eval)

    timing = studies.run_transfer(TRANSFER, tmp_path, workers=1, seeds=(0, 2),
                                  train_backends=("pybullet",))
    assert trained == ["pybullet"] and timing["evaluations"] == 4
    assert sorted(queued) == sorted((f"policies/{m}/pybullet/{s}", "sapien", s)
                                    for m in studies.TRANSFER_METHODS for s in (0, 2))
    assert json.loads((tmp_path / "transfer" / "1.json").read_text())["backend"] == "sapien"
    assert (tmp_path / "transfer" / "timing-pybullet.json").exists()

    trained.clear()
    queued.clear()
    studies.run_transfer(TRANSFER, tmp_path, workers=1, seeds=(1,))
    assert trained == ["pybullet", "sapien"]
    assert sorted(queued) == sorted((f"policies/{m}/{b}/1", o, 1)
                                    for m in studies.TRANSFER_METHODS
                                    for b, o in (("pybullet", "sapien"), ("sapien", "pybullet")))
    assert (tmp_path / "transfer" / "timing-pybullet-sapien.json").exists()

    # a trained record that names no saved policy
    path = next((tmp_path / "block-insertion").rglob("*.json"))
    rec = json.loads(path.read_text())
    del rec["extra"]["checkpoint"]
    monkeypatch.setattr(transfer, "run_study", lambda *a, **k: {"wall_s": 0.0})
    path.write_text(json.dumps(rec))
    with pytest.raises(ValueError, match="names no saved policy"):
        studies.run_transfer(TRANSFER, tmp_path, workers=1, seeds=(0, 1, 2))
