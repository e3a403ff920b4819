"""Tests for resbench.results.tables and .plots on synthetic records, against hand computation."""

import csv
import json
import math

import numpy as np
import pytest

from helpers import synthetic_record, write_record
from resbench.results import tables
from resbench.results.plots import curve_summary, plot_curves
from resbench.results.records import validate_record

TASK = "block-insertion-v1"
RES = "residual-always"



def _outcomes(k: int, n: int = 20):
    return tuple([1] * k + [0] * (n - k))


# Every method is scored on the same 20 evaluation episodes per seed.
# promp: 10/20, 5/20, 15/20.
PROMP = {0: _outcomes(10), 1: _outcomes(5), 2: _outcomes(15)}
# residual-always after 20 training episodes: 12/20, 10/20, 14/20 on the evaluation set, with
# curve points (on the subset) at 0 and 10.
RESID = {0: (12, [(0, 0.0), (10, 0.2)]), 1: (10, [(0, 0.0), (10, 0.4)]),
         2: (14, [(0, 0.0), (10, 0.0)])}


def _records(backend="pybullet"):
    recs = [synthetic_record(method="promp", backend=backend, seed=s, successes=o)
            for s, o in PROMP.items()]
    recs += [synthetic_record(method=RES, backend=backend, seed=s, train_episodes=20, curve=c,
                              successes=_outcomes(k)) for s, (k, c) in RESID.items()]
    return recs


def _row(rows, method):
    (r,) = [r for r in rows if r.method == method]
    return r


def test_helper_records_are_valid():
    for rec in _records():
        assert validate_record(rec) is rec


def test_score_table_matches_hand_computation():
    rows = tables.score_table(_records(), reps=300)
    assert [(r.method, r.budget) for r in rows] == [("promp", 0), (RES, 20)]

    # promp: seeds 0.5, 0.25, 0.75. 3 seeds -> nothing trimmed, IQM = mean.
    # std (ddof 1) = sqrt((0 + 0.0625 + 0.0625) / 2) = 0.25. PoI vs itself is not reported.
    r = _row(rows, "promp")
    assert (r.n_seeds, r.eval_episodes, r.iqm, r.mean, r.std) == \
        pytest.approx((3, 20, 0.5, 0.5, 0.25))
    assert math.isnan(r.poi) and math.isnan(r.poi_ci_low)

    # residual: 0.6, 0.5, 0.7 -> mean 0.6, std 0.1.
    # PoI vs promp (0.5, 0.25, 0.75): 0.6 beats 0.5, 0.25 (2); 0.5 ties 0.5, beats 0.25 (1.5);
    # 0.7 beats two (2) -> 5.5/9.
    r = _row(rows, RES)
    assert (r.n_seeds, r.eval_episodes, r.iqm, r.mean, r.std) == \
        pytest.approx((3, 20, 0.6, 0.6, 0.1))
    assert r.poi == pytest.approx(5.5 / 9)
    assert r.baseline == "promp" and r.baseline_seeds == 3
    assert r.commits == "0123456789ab" and r.protocol == "resbench-eval/1"
    for r in rows:
        assert r.iqm_ci_low <= r.iqm <= r.iqm_ci_high
        assert r.iqm_ci_low >= 0.0 and r.iqm_ci_high <= 1.0


def test_the_score_is_the_final_point_not_the_curve():
    # Curve points below the budget (subset evaluations) never enter the table.
    rows = tables.score_table(_records(), reps=50)
    assert _row(rows, RES).mean == pytest.approx(0.6)


def test_iqm_trims_with_eight_seeds():
    # Success rates 0.0, 0.2 .. 0.8: cut 2 each end -> mean(.3, .4, .5, .6) = 0.45;
    # the outlier seed at 0.0 leaves the IQM unchanged but moves the mean.
    recs = [synthetic_record(method=RES, seed=s, train_episodes=10, successes=_outcomes(k, 10))
            for s, k in enumerate([0, 2, 3, 4, 5, 6, 7, 8])]
    (r,) = tables.score_table(recs, reps=100)
    assert r.iqm == pytest.approx(0.45)
    assert r.mean == pytest.approx(3.5 / 8)
    assert r.n_seeds == 8 and r.baseline_seeds == 0 and math.isnan(r.poi)


def test_score_table_is_reproducible_and_rows_do_not_depend_on_other_records():
    a = tables.score_table(_records(), reps=200, rng_seed=3)
    assert a == tables.score_table(_records(), reps=200, rng_seed=3)
    b = tables.score_table(_records() + _records("sapien"), reps=200, rng_seed=3)
    assert [r for r in b if r.backend == "pybullet"] == a
    assert {r.backend for r in b} == {"pybullet", "sapien"}


def test_baseline_is_matched_on_the_same_backend():
    recs = [r for r in _records("pybullet") if r["cell"]["method"] == RES] + \
           [r for r in _records("sapien") if r["cell"]["method"] == "promp"]
    rows = tables.score_table(recs, reps=50)
    res = [r for r in rows if r.method == RES]
    assert res and all(math.isnan(r.poi) and r.baseline_seeds == 0 for r in res)


def test_records_of_two_resolved_specs_are_not_pooled():
    # Same request (cell), but a default of the task config differs: two resolved specs.
    recs = _records() + [synthetic_record(method="promp", seed=5, successes=_outcomes(3),
                                          task_config={"clearance": 0.003})]
    with pytest.raises(tables.TableError, match=r"2 resolved specs .*task\.config\.clearance"):
        tables.score_table(recs, reps=10)


def test_cells_with_other_overrides_are_rows_of_their_own_beside_the_baseline():
    # The sweeps of two files in one directory: the same method with and without an override.
    # Each is a row; the bare method name is the baseline; a stale mix within one of them is
    # still refused.
    ovr = {"method": {"gradient_steps": 4, "net": [64, 64]}}
    recs = _records() + [
        synthetic_record(method="promp", seed=s, successes=_outcomes(k), overrides=ovr,
                         method_config={"gradient_steps": 4, "net": [64, 64]})
        for s, k in ((0, 20), (1, 20), (2, 18))]
    rows = tables.score_table(recs, reps=100, baseline="promp")
    label = "promp [method.gradient_steps=4, method.net=[64,64]]"
    assert [r.method for r in rows] == ["promp", label, RES]
    plain, other = _row(rows, "promp"), _row(rows, label)
    assert (plain.mean, other.mean) == pytest.approx((0.5, (1 + 1 + 0.9) / 3))
    assert math.isnan(plain.poi) and other.poi == pytest.approx(1.0)   # every seed beats 0.75
    assert plain == _row(tables.score_table(_records(), reps=100), "promp")   # CI unchanged
    # overrides that every cell of a method shares are no part of its label
    shared = {"task": {"episode_seconds": 1.0}}
    same = [synthetic_record(method=m, seed=s, successes=_outcomes(k), overrides=shared,
                             train_episodes=b)
            for m, b, ks in (("promp", 0, (10, 5, 15)), (RES, 20, (12, 10, 14)))
            for s, k in enumerate(ks)]
    same += [synthetic_record(method=RES, seed=s, successes=_outcomes(20), train_episodes=20,
                              overrides={**shared, "method": {"lr": 0.1}},
                              method_config={"lr": 0.1}) for s in range(3)]
    rows = tables.score_table(same, reps=50)
    assert [r.method for r in rows] == ["promp", RES, f"{RES} [method.lr=0.1]"]
    assert _row(rows, RES).poi == pytest.approx(_row(tables.score_table(_records(), reps=50),
                                                      RES).poi)
    stale = synthetic_record(method="promp", seed=3, successes=_outcomes(1), overrides=ovr,
                             method_config={"gradient_steps": 2, "net": [64, 64]})
    with pytest.raises(tables.TableError, match=r"2 resolved specs .*gradient_steps: 4 -> 2|"
                                                r"2 resolved specs .*gradient_steps: 2 -> 4"):
        tables.score_table(recs + [stale], reps=10)
    assert {c.method for c in curve_summary(recs, reps=20)} == {"promp", label, RES}


def test_baseline_scored_on_other_episodes_is_refused():
    # A baseline on another task config (or another evaluation-set size) was scored on other
    # episodes: no probability of improvement between them.
    recs = [r for r in _records() if r["cell"]["method"] == RES]
    recs += [synthetic_record(method="promp", seed=s, successes=o,
                              task_config={"clearance": 0.003}) for s, o in PROMP.items()]
    with pytest.raises(tables.TableError, match="scored on different episodes"):
        tables.score_table(recs, reps=10)


def test_duplicate_seed_is_refused():
    recs = _records() + [synthetic_record(method="promp", seed=0, successes=_outcomes(20))]
    with pytest.raises(tables.TableError, match=r"seed\(s\) \[0\] appear in two records"):
        tables.score_table(recs, reps=10)


def test_load_cells_skips_and_reports_corrupt_and_failed_records(tmp_path):
    good = [write_record(tmp_path, r) for r in _records()]
    corrupt = tmp_path / "block-insertion-v1" / "promp" / "pybullet" / "seed9-0123456789ab.json"
    corrupt.write_text('{"schema": "resbench.record/2", "status": "o')      # a cut-off write
    failed = write_record(tmp_path, synthetic_record(method=RES, seed=7, status="failed"))
    (tmp_path / ".hidden.json.tmp").write_text("{")                          # a temp file
    (corrupt.parent / "seed0-0123456789ab.json.stale-20240101").write_text("{}")  # kept stale
    (tmp_path / "notes.json").write_text("{}")                      # not named like a record

    recs, skipped = tables.load_cells(tmp_path)
    assert len(recs) == len(good)
    assert {p for p, _ in skipped} == {corrupt, failed}
    reasons = dict(skipped)
    assert "partial JSON" in reasons[corrupt]
    assert "run failed" in reasons[failed] and "boom" in reasons[failed]
    assert tables.score_table(recs, reps=50) == tables.score_table(_records(), reps=50)


def test_load_cells_missing_directory(tmp_path):
    with pytest.raises(FileNotFoundError, match="no results directory"):
        tables.load_cells(tmp_path / "nope")


def test_outputs(tmp_path):
    rows = tables.score_table(_records(), reps=100)
    md = tables.to_markdown(rows)
    lines = md.strip().splitlines()
    assert len(lines) == 2 + len(rows)
    assert "P(> promp)" in lines[0] and "commit" in lines[0]
    assert f"| {TASK} | {RES} | pybullet | 20 | 3 × 20 | 0.60 [" in md
    assert "0.60 ± 0.10" in md and "0.61 [" in md

    p = tables.write_csv(rows, tmp_path / "out" / "table.csv")
    with open(p, newline="") as f:
        got = list(csv.DictReader(f))
    assert len(got) == len(rows)
    assert got[0]["method"] == "promp" and got[0]["poi"] == ""          # NaN -> blank
    assert float(got[-1]["mean"]) == pytest.approx(0.6)

    j = tables.write_json(rows, tmp_path / "out" / "table.json")
    data = json.loads(j.read_text())
    assert data["schema"] == tables.TABLE_SCHEMA
    assert data["rows"][0]["poi"] is None                               # NaN -> null
    assert data["rows"] == [r.to_dict() for r in rows]
    assert sorted(x.name for x in (tmp_path / "out").iterdir()) == ["table.csv", "table.json"]


# ---------------------------------------------------------------------------------------------
# Plots


def test_curve_summary_numbers():
    curves = {c.method: c for c in curve_summary(_records(), reps=100)}
    res = curves[RES]
    np.testing.assert_allclose(res.x, [0, 10, 20])
    np.testing.assert_allclose(res.iqm, [0.0, 0.2, 0.6])      # < 4 seeds: IQM = mean
    np.testing.assert_array_equal(res.n_seeds, [3, 3, 3])
    assert np.all(res.ci_low <= res.iqm) and np.all(res.iqm <= res.ci_high)
    assert curves["promp"].flat and curves["promp"].iqm[0] == pytest.approx(0.5)


def test_plot_curves_writes_a_png(tmp_path):
    path = plot_curves(_records() + _records("sapien"), tmp_path / "plots" / "curves.png",
                       reps=50)
    data = path.read_bytes()
    assert data.startswith(b"\x89PNG\r\n\x1a\n") and len(data) > 1000
    assert [p.name for p in path.parent.iterdir()] == ["curves.png"]


def test_plot_curves_rejects_no_records(tmp_path):
    with pytest.raises(ValueError, match="no records"):
        plot_curves([], tmp_path / "x.png")


def test_baseline_with_another_evaluation_set_size_is_refused():
    recs = [r for r in _records() if r["cell"]["method"] == RES]
    recs += [synthetic_record(method="promp", seed=s, successes=(1, 0, 0, 1)) for s in range(3)]
    with pytest.raises(tables.TableError, match="eval_episodes: 4 -> 20"):
        tables.score_table(recs, reps=10)
