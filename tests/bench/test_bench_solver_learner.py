"""The learner half of the solver-iteration rule (``resbench.bench.solver_learner``): the
paired cells, the verdict's arithmetic and margin, a resumable measurement, and the CLI's
refusals. The runs themselves are the fake cell function's (a real one takes 10–15 min)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmark"))
from fake_cells import make_record  # noqa: E402

from resbench.bench import solver_learner as m  # noqa: E402
from resbench.cli import main  # noqa: E402


def test_the_cells_pair_today_with_each_candidate_seed_by_seed():
    cells = m.learner_cells("write-on-paper", "sapien", [4, 6], [100, 101, 102], 10)
    assert sorted(cells) == [(n, s) for n in (0, 4, 6) for s in (100, 101, 102)]
    assert cells[(0, 100)].cell.overrides == {}
    assert cells[(4, 101)].cell.overrides == {"task": {"sapien_solver_iterations": 4}}
    assert cells[(4, 101)].task["config"]["sapien_solver_iterations"] == 4
    assert {rc.cell.method for rc in cells.values()} == {"residual-ppo"}
    assert {rc.cell.train_episodes for rc in cells.values()} == {10}


def _seeds(final, prior):
    return {s: {"final": f, "prior": p} for s, f, p in zip((100, 101, 102), final, prior)}


def test_the_verdict_is_the_mean_paired_drop_against_the_margin():
    ref = _seeds([0.5, 0.8, 0.3], [0.4, 0.4, 0.2])
    worse = _seeds([0.3, 0.3, 0.3], [0.4, 0.4, 0.2])              # final: −0.23 on average
    close = _seeds([0.46, 0.78, 0.2], [0.4, 0.42, 0.2])           # final −0.053, prior +0.007
    edge = _seeds([0.45, 0.75, 0.25], [0.35, 0.35, 0.15])         # both exactly −0.05
    v = m.verdict({0: ref, 4: worse, 6: close, 8: edge}, [4, 6, 8])
    assert v["4"]["final"]["mean"] == pytest.approx(-0.7 / 3)
    assert v["4"]["final"]["differences"] == pytest.approx([-0.2, -0.5, 0.0])
    assert v["4"]["final"]["ci_low"] <= v["4"]["final"]["mean"] <= v["4"]["final"]["ci_high"]
    assert v["4"]["prior"]["mean"] == pytest.approx(0.0)
    assert v["4"]["not_worse"] is False
    assert v["6"]["not_worse"] is False                          # −0.053 is past the margin
    assert v["8"]["final"]["mean"] == pytest.approx(-0.05) and v["8"]["not_worse"] is True
    missing = m.verdict({0: ref, 4: {100: ref[100], 101: ref[101]}}, [4])
    assert missing["4"]["not_worse"] is None                     # a seed short: no verdict
    no_prior = m.verdict({0: ref, 4: _seeds([0.5, 0.8, 0.3], [None] * 3)}, [4])
    assert no_prior["4"]["not_worse"] is None and no_prior["4"]["prior"] is None


def test_a_measurement_runs_each_cell_once_and_resumes(tmp_path, monkeypatch):
    calls = []

    def run(rc, work_dir=None):
        calls.append((rc.cell.seed, rc.cell.overrides))
        return make_record(rc)
    # the prior alone, as scored from each run's saved prior: here a function of the record
    monkeypatch.setattr(m, "_prior_alone",
                        lambda rec, rc, evals, workers: round(rec["success_rate"] / 2, 3))
    out = tmp_path / "learner.json"
    args = dict(task="write-on-paper", backend="sapien", candidates=[4],
                records=tmp_path / "records", out=out, episodes=4, run=run, say=lambda s: None)
    res = m.measure(**args)
    assert len(calls) == 6 and len(res["records"]) == 6
    on_disk = json.loads(out.read_text())
    assert on_disk["per_count"] == res["per_count"]
    finals = {k: r["final"] for k, r in res["records"].items()}
    d = [finals[f"4/{s}"] - finals[f"0/{s}"] for s in (100, 101, 102)]
    assert res["per_count"]["4"]["final"]["differences"] == pytest.approx(d)
    assert res["per_count"]["4"]["not_worse"] == (sum(d) / 3 >= -m.NOT_WORSE_MARGIN and
                                                  sum(d) / 6 >= -m.NOT_WORSE_MARGIN)
    assert res["fewest_passing_learner_rule"] == (4 if res["per_count"]["4"]["not_worse"]
                                                  else None)
    again = m.measure(**args)                                  # every record kept: none rerun
    assert len(calls) == 6 and again["per_count"] == res["per_count"]
    lines = m.table(again)
    assert lines[2].startswith("| today | ") and lines[3].startswith("| 4 | ")


def test_the_cli_refuses_fewer_than_three_seeds_and_a_missing_teacher_result(tmp_path, capsys):
    base = ["bench", "solver-iterations", "write-on-paper", "--backend", "sapien", "--learner",
            "--out", str(tmp_path)]
    assert main([*base, "--iterations", "4", "--seeds", "100", "101"]) == 2
    assert "pairs at least 3 seeds" in capsys.readouterr().err
    assert main(base) == 2
    assert "run `benchmark bench solver-iterations write-on-paper-v1 --backend sapien` first" in \
        capsys.readouterr().err
    (tmp_path / "solver_iterations_write-on-paper-v1_sapien.json").write_text(
        json.dumps({"fewest_passing_teacher_rule": None}))
    assert main(base) == 2
    assert "today's count stays" in capsys.readouterr().err


def test_no_run_tables_the_records_there_are_and_names_the_missing(tmp_path, monkeypatch):
    monkeypatch.setattr(m, "_prior_alone", lambda rec, rc, evals, workers: 0.2)
    records = tmp_path / "records"
    cells = m.learner_cells("write-on-paper", "sapien", [4], [100, 101, 102], 4)
    from resbench.results.records import record_path, write_json_atomic
    for key in ((0, 100), (4, 100)):
        write_json_atomic(record_path(records, cells[key].cell), make_record(cells[key]))
    res = m.measure("write-on-paper", "sapien", [4], records, tmp_path / "r.json", episodes=4,
                    run=None, run_missing=False, say=lambda s: None)
    assert sorted(res["missing"]) == ["0/101", "0/102", "4/101", "4/102"]
    assert res["per_count"]["4"]["final"]["seeds"] == [100]
    assert res["per_count"]["4"]["not_worse"] is None and res["fewest_passing_learner_rule"] is None


def test_block_insertion_pairs_the_variance_gate_with_its_promp_at_each_count(tmp_path):
    """Block insertion's learner half: residual SAC with the variance gate at 50 episodes, its
    prior alone the promp cell at the same count (both run once, then reused)."""
    calls = []

    def run(rc, work_dir=None):
        calls.append((rc.cell.method, rc.cell.seed, rc.cell.overrides))
        return make_record(rc)
    res = m.measure("block-insertion", "pybullet", [5], tmp_path / "records",
                    tmp_path / "bi.json", run=run, say=lambda s: None)
    assert (res["method"], res["prior_method"], res["train_episodes"]) == (
        "residual-variance-gate", "promp", 50)
    assert sorted({c[0] for c in calls}) == ["promp", "residual-variance-gate"]
    assert len(calls) == 12
    promp5 = [c for c in calls if c[0] == "promp" and c[2]]
    assert {c[2]["task"]["pybullet_solver_iterations"] for c in promp5} == {5}
    assert all(r["prior_alone"] is not None for r in res["records"].values())
    assert res["per_count"]["5"]["not_worse"] in (True, False)
    m.measure("block-insertion", "pybullet", [5], tmp_path / "records", tmp_path / "bi.json",
              run=run, say=lambda s: None)
    assert len(calls) == 12                                   # all kept


def test_todays_count_is_found_as_the_cell_that_sets_it_to_zero(tmp_path, monkeypatch):
    """``benchmark run ... --set task.sapien_solver_iterations=0`` is today's count under
    another cell key: the measurement takes its record and does not run the cell again."""
    from resbench.cell import Cell, resolve_cell
    from resbench.results.records import record_path, write_json_atomic
    monkeypatch.setattr(m, "_prior_alone", lambda rec, rc, evals, workers: 0.2)
    records = tmp_path / "records"
    paths = {}
    for seed in (100, 101, 102):
        rc = resolve_cell(Cell("write-on-paper", "residual-ppo", "sapien", seed, 4,
                               {"task": {"sapien_solver_iterations": 0}}))
        paths[seed] = write_json_atomic(record_path(records, rc.cell), make_record(rc))
    res = m.measure("write-on-paper", "sapien", [4], records, tmp_path / "r.json", episodes=4,
                    run=None, run_missing=False, say=lambda s: None)
    assert sorted(res["missing"]) == ["4/100", "4/101", "4/102"]
    assert {k: r["path"] for k, r in res["records"].items()} == {
        f"0/{s}": str(p) for s, p in paths.items()}
