"""``benchmark study``: a study's arms run as resumable sweeps, and its table scores each arm
(IQM + CI of the study's score across seeds, P(improvement) against its baseline arm) beside the
published numbers; every registered study resolves against the real registries."""

from __future__ import annotations

import json

import pytest

from fake_cells import fake_resolver
from resbench import studies
from resbench.baselines.methods import resolve_method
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
    assert a["env_steps"] == 40 and b["published"] == 0.9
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
    studies.run_study(STUDY, "sapien", tmp_path, LocalExecutor(2),       # a partial run (the
                      cell_fn="fake_cells:scored_cell", resolver=fake_resolver,  # transfer's)
                      resolve_task=lambda t: t, episode_steps=lambda t: 10, write_timing=False)
    assert not (tmp_path / "toy" / "timing-sapien.json").exists()


def test_all_arms_share_one_pool_seed_by_seed(tmp_path, monkeypatch):
    import resbench.sweeps.run as sweep_run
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
    import dataclasses

    import resbench.sweeps.run as sweep_run
    asked = []
    real = sweep_run.run_cells

    def spy(cells, *a, **kw):
        asked.append([(rc.cell.seed, rc.cell.method) for rc in cells])
        return real(cells, *a, **kw)

    def resolver(cell, task_config=None):
        rc = fake_resolver(cell, task_config)
        return dataclasses.replace(rc, method={**rc.method, "learns": cell.method != "fixed"})

    study = studies.Study(
        "order", "x", published_finding="-",
        arms=(studies.Arm("f", "t", "fixed", {"level": 0.1}),
              studies.Arm("a", "t", "m", {"level": 0.2}),
              studies.Arm("b", "t", "n", {"level": 0.8})),
        baseline="f", seeds=(0, 1), budget_steps=40)
    monkeypatch.setattr(sweep_run, "run_cells", spy)
    studies.run_study(study, "pybullet", tmp_path, LocalExecutor(1),
                      cell_fn="fake_cells:scored_cell", resolver=resolver,
                      resolve_task=lambda t: t, episode_steps=lambda t: 10)
    assert asked == [[(0, "m"), (0, "n"), (1, "m"), (1, "n"), (0, "fixed"), (1, "fixed")]]


def test_failed_cells_are_left_out_and_said(tmp_path):
    bad = studies.Study("bad", "x", published_finding="-",
                        arms=(studies.Arm("fine", "t", "ok"), studies.Arm("boom", "t", "raise")),
                        seeds=(0,), budget_steps=10)
    studies.run_study(bad, "pybullet", tmp_path, LocalExecutor(1),
                      cell_fn="fake_cells:by_method", resolver=fake_resolver,
                      resolve_task=lambda t: t, episode_steps=lambda t: 10)
    rows, notes = studies.study_table(bad, "pybullet", tmp_path)
    assert [r["arm"] for r in rows] == ["fine"]
    assert notes[0].startswith("left out") and "fake failure" in notes[0]
    assert notes[1:] == ["boom: no records on pybullet"]


def test_a_table_scores_one_budget_and_says_which_records_it_left_out(tmp_path):
    """A quick run (``--budget-steps 20``) beside the full one leaves both budgets' records in
    the study's folder: each table is of one budget, each seed once, the others named."""
    kw = dict(cell_fn="fake_cells:scored_cell", resolver=fake_resolver,
              resolve_task=lambda t: t, episode_steps=lambda t: 10)
    studies.run_study(STUDY, "pybullet", tmp_path, LocalExecutor(1), budget_steps=20, **kw)
    studies.run_study(STUDY, "pybullet", tmp_path, LocalExecutor(1), **kw)
    for budget, episodes in ((None, 4), (40, 4), (20, 2)):
        rows, notes = studies.study_table(STUDY, "pybullet", tmp_path, budget_steps=budget,
                                          episode_steps=lambda t: 10)
        assert [r["seeds"] for r in rows] == [[0, 1, 2]] * 2
        assert {r["train_episodes"] for r in rows} == {episodes}
        assert {r["env_steps"] for r in rows} == {10 * episodes}
        other = 6 - episodes
        assert notes == [f"{arm.label}: left out 3 records of another budget (training episodes "
                         f"[{other}], this table's {episodes}; --budget-steps tables them)"
                         for arm in STUDY.arms]
    rows, notes = studies.study_table(STUDY, "pybullet", tmp_path, budget_steps=30,
                                      episode_steps=lambda t: 10)
    assert rows == [] and notes[-1] == "b 2: no records on pybullet of 3 training episodes"
    records, _ = studies.load_cells(tmp_path / STUDY.name)
    with pytest.raises(ValueError, match=r"seed\(s\) \[0, 1, 2\] \(training episodes \[2, 4\]\)"):
        studies.arm_records(STUDY.arm("a"), "pybullet", records)      # both budgets: refused


def test_a_fixed_methods_records_are_in_every_budgets_table(tmp_path):
    """A method that does not learn (``promp``) runs with 0 training episodes whatever the
    study's budget (``resolve_cell``): its records belong in the table of every budget."""
    import dataclasses

    def resolver(cell, task_config=None):
        if cell.method == "fixed":
            cell = dataclasses.replace(cell, train_episodes=0)
        return fake_resolver(cell, task_config)

    study = studies.Study("fx", "x", published_finding="-",
                          arms=(studies.Arm("f", "t", "fixed", {"level": 0.1}),
                                studies.Arm("a", "t", "m", {"level": 0.2})),
                          baseline="f", seeds=(0, 1), budget_steps=40)
    studies.run_study(study, "pybullet", tmp_path, LocalExecutor(1),
                      cell_fn="fake_cells:scored_cell", resolver=resolver,
                      resolve_task=lambda t: t, episode_steps=lambda t: 10)
    for budget in (None, 40):
        rows, notes = studies.study_table(study, "pybullet", tmp_path, budget_steps=budget,
                                          episode_steps=lambda t: 10)
        assert [(r["arm"], r["train_episodes"], r["seeds"]) for r in rows] == [
            ("f", 0, [0, 1]), ("a", 4, [0, 1])] and notes == []


@pytest.mark.parametrize("name", sorted(studies.STUDIES))
def test_every_registered_study_resolves_with_the_real_registries(name):
    study = studies.STUDIES[name]
    assert study.baseline is None or study.arm(study.baseline)
    sweeps = studies.study_sweeps(study, "sapien", study.seeds)
    assert sorted(lab for labels, _ in sweeps for lab in labels) == \
        sorted(a.label for a in study.arms)
    for labels, spec in sweeps:
        for method in spec.methods:
            budget = spec.train_episodes if resolve_method(method).learns else 0
            rc = resolve_cell(Cell(task=spec.tasks[0], method=method, backend="sapien", seed=0,
                                   train_episodes=budget,
                                   overrides=dict(spec.overrides)))
            assert rc.method["name"] == method
        T = studies._episode_steps(spec.tasks[0])
        if study.train_episodes is not None:
            assert spec.train_episodes == study.train_episodes
        else:
            assert spec.train_episodes * T >= study.budget_steps > (spec.train_episodes - 1) * T


def test_cli_lists_studies_and_refuses_unknown_ones(capsys, tmp_path):
    assert main(["study", "list"]) == 0
    out = capsys.readouterr().out
    assert "uncertainty:" in out and "noise 0.005" in out
    assert "5 seeds, 50 training episodes a run" in out and "3 seeds, 200000 env steps" in out
    assert main(["study", "uncertanity", "--backend", "sapien"]) == 2
    assert "Did you mean uncertainty" in capsys.readouterr().err
    assert main(["study", "uncertainty"]) == 2
    assert main(["study", "transfer", "--table-only", "--out", str(tmp_path)]) == 2
    assert "run `benchmark study transfer" in capsys.readouterr().err


def test_transfer_table_puts_each_engine_pair_in_its_cell(tmp_path):
    from fake_cells import make_record
    from resbench.results.records import record_path, write_json_atomic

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
    rows, md = studies.transfer_table(tmp_path)
    assert {(r["train"], r["eval"]) for r in rows} == {
        (a, b) for a in ("pybullet", "sapien") for b in ("pybullet", "sapien")}
    assert all(r["method"] == "residual-variance-gate" and r["seeds"] == [0, 1, 2] for r in rows)
    assert "**residual-variance-gate**" in md and "| sapien | " in md
    assert "residual-distance-gate" not in md          # no records: no table


def test_consistency_analysis_draws_each_arm_subset_as_the_prior_would(tmp_path, monkeypatch):
    """On a toy dataset of three groups (pool shrunk to 44, k to 3): the figure and JSON are
    written, each subset is the ``bc`` method's own selection, and the consistency subset is
    more alike than the whole pool."""
    import dataclasses
    import sys
    from pathlib import Path
    sys.path.insert(0, str(Path(__file__).parents[1] / "tasks"))
    from test_consistency import _toy_dataset

    ds = _toy_dataset(tmp_path / "toy.h5")
    small = {"consistency (reward) 50": {"subset_n": 20, "clusters": 3},
             "reward 10": {}, "consistency 10": {"clusters": 3}, "all 500": {}}
    base = studies.STUDIES["consistency"]
    arms = tuple(dataclasses.replace(a, method_overrides={"prior": {
        **a.method_overrides["prior"], "pool": 44, **small[a.label]}}) for a in base.arms)
    monkeypatch.setitem(studies.STUDIES, "consistency", dataclasses.replace(base, arms=arms))
    res = studies.consistency_analysis("pybullet", tmp_path / "out", dataset_path=ds.path)
    root = tmp_path / "out" / "consistency"
    assert json.loads((root / "analysis-pybullet.json").read_text())["subsets"] == \
        json.loads(json.dumps(res["subsets"]))
    assert (root / "consistency-tsne-pybullet.png").stat().st_size > 10_000
    sub = res["subsets"]
    assert [sub[k]["n"] for k in small] == [20, 10, 10, 44]
    assert max(sub["consistency 10"]["episode_ids"]) < 15          # the tight group
    assert sub["consistency 10"]["similarity"] > sub["all 500"]["similarity"]
    assert sub["consistency 10"]["published_similarity"] == 0.9639
    assert len(res["embedding"]) == 44
    md = studies.consistency_markdown(res)
    assert "| consistency 10 | consistency, k = 3 | 10 |" in md


def test_analysis_only_is_refused_for_a_study_without_one(capsys, tmp_path):
    assert main(["study", "noise", "--backend", "pybullet", "--analysis-only",
                 "--out", str(tmp_path)]) == 2
    assert "--analysis-only is for the consistency study" in capsys.readouterr().err


def test_transfer_scores_each_trained_policy_on_the_other_engine(tmp_path, monkeypatch):
    """``run_transfer``'s orchestration, with training and scoring faked: every trained gate
    policy of the asked seeds is queued once, on the engine it was not trained on; one direction
    trains on its engine only and keeps its own timing file; a record without a saved policy is
    a clear error."""
    from fake_cells import make_record
    from resbench.results.records import record_path, write_json_atomic

    trained, queued = [], []

    def fake_study(study, backend, out, executor, *, seeds, write_timing, **kw):
        assert [a.method for a in study.arms] == list(studies.TRANSFER_METHODS)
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

    monkeypatch.setattr(studies, "run_study", fake_study)
    monkeypatch.setattr(studies, "_queue_eval", fake_queue)
    monkeypatch.setattr(studies, "_eval_one", fake_eval)

    timing = studies.run_transfer(tmp_path, workers=1, seeds=(0, 2),
                                  train_backends=("pybullet",))
    assert trained == ["pybullet"] and timing["evaluations"] == 4
    assert sorted(queued) == sorted((f"policies/{m}/pybullet/{s}", "sapien", s)
                                    for m in studies.TRANSFER_METHODS for s in (0, 2))
    assert json.loads((tmp_path / "transfer" / "1.json").read_text())["backend"] == "sapien"
    assert (tmp_path / "transfer" / "timing-pybullet.json").exists()

    trained.clear()
    queued.clear()
    studies.run_transfer(tmp_path, workers=1, seeds=(1,))
    assert trained == ["pybullet", "sapien"]
    assert sorted(queued) == sorted((f"policies/{m}/{b}/1", o, 1)
                                    for m in studies.TRANSFER_METHODS
                                    for b, o in (("pybullet", "sapien"), ("sapien", "pybullet")))
    assert (tmp_path / "transfer" / "timing-pybullet-sapien.json").exists()

    # a trained record that names no saved policy
    path = next((tmp_path / "block-insertion").rglob("*.json"))
    rec = json.loads(path.read_text())
    del rec["extra"]["checkpoint"]
    monkeypatch.setattr(studies, "run_study", lambda *a, **k: {"wall_s": 0.0})
    path.write_text(json.dumps(rec))
    with pytest.raises(ValueError, match="names no saved policy"):
        studies.run_transfer(tmp_path, workers=1, seeds=(0, 1, 2))


def _defaulting_resolver(cell, task_config=None):
    """``fake_resolver``, but the method override ``epochs = 150`` is the default: dropped from
    the resolved config, as the real resolver's defaults make two requests one spec."""
    import dataclasses
    rc = fake_resolver(cell, task_config)
    cfg = {k: v for k, v in rc.method["config"].items() if not (k == "epochs" and v == 150)}
    return dataclasses.replace(rc, method={**rc.method, "config": cfg})


SOURCE = studies.Study("src", "Source", published_finding="-", seeds=(0, 1, 2), budget_steps=40,
                       arms=(studies.Arm("x", "t", "m", {"level": 0.2}),))
SHARER = studies.Study("dst", "Sharer", published_finding="-", seeds=(0, 1, 2), budget_steps=40,
                       arms=(studies.Arm("same", "t", "m", {"level": 0.2, "epochs": 150}),
                             studies.Arm("other", "t", "m", {"level": 0.5})), baseline="same")


def _run(study, tmp_path, **kw):
    return studies.run_study(study, "pybullet", tmp_path, LocalExecutor(1),
                             cell_fn="fake_cells:scored_cell", resolver=_defaulting_resolver,
                             resolve_task=lambda t: t, episode_steps=lambda t: 10, **kw)


def test_a_cell_already_run_by_another_study_is_shared_not_trained_again(tmp_path):
    from resbench.results.tables import load_cells
    _run(SOURCE, tmp_path)
    src_recs = {r["cell"]["seed"]: r for r in load_cells(tmp_path / "src")[0]}
    # the source study scored its checkpoints: the sharer takes those scores
    ck = tmp_path / "src-checkpoint-evals"
    ck.mkdir()
    (ck / "scores-pybullet.json").write_text(json.dumps({"records": {
        studies._record_key(r): {"iterations": [1, 2], "success": [0.5, 0.7], "score": 0.6,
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
    from resbench.results.records import iter_records, write_json_atomic
    _run(SOURCE, tmp_path)
    for path, rec in iter_records(tmp_path / "src"):
        rec["code"] = {**rec["code"], "source_hash": "0" * 12}
        write_json_atomic(path, rec)
    import shutil
    shutil.copytree(tmp_path / "src", tmp_path / "b" / "src")
    assert _run(SHARER, tmp_path, reuse_stale=False)["ran"] == 6
    assert len(_run(SHARER, tmp_path / "b", reuse_stale=True)["shared"]) == 3


def test_the_studies_own_shared_arms_resolve_to_one_spec():
    """quality's "random 50" is size's, fit's "150 epochs" quality's "highest 50": the claim of
    the module's docstring, with the real registries."""
    def spec(study, label):
        arm = studies.STUDIES[study].arm(label)
        return resolve_cell(Cell(task=arm.task, method=arm.method, backend="sapien", seed=0,
                                 train_episodes=2223,
                                 overrides={"method": arm.method_overrides})).spec_hash
    assert spec("quality", "random 50") == spec("size", "random 50")
    assert spec("fit", "150 epochs") == spec("quality", "highest 50")
    assert spec("fit", "100 epochs") != spec("quality", "highest 50")
