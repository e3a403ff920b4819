"""Tests for resbench.tables (and resbench.plot) on synthetic records, against hand computation."""

import csv
import json
import math

import numpy as np
import pytest

from helpers import synthetic_record, write_record
from resbench import tables
from resbench.plot import curve_summary, plot_curves
from resbench.records import validate_record

TASK = "block-insertion-v1"
RES = "residual-always"

# promp (no curve): final success over 4 episodes per seed: 2/4, 1/4, 3/4.
PROMP = {0: (1, 1, 0, 0), 1: (1, 0, 0, 0), 2: (1, 1, 1, 0)}
# residual-always curves (train_episodes -> success rate); seed 1 stopped before 30 episodes.
CURVES = {0: [(10, 0.2), (20, 0.6), (30, 0.8)],
          1: [(10, 0.4), (20, 0.5)],
          2: [(10, 0.0), (20, 0.7), (30, 0.9)]}


def _records(backend="pybullet"):
    recs = [synthetic_record(method="promp", backend=backend, seed=s, successes=o)
            for s, o in PROMP.items()]
    recs += [synthetic_record(method=RES, backend=backend, seed=s, curve=c, successes=(1, 0))
             for s, c in CURVES.items()]
    return recs


def _row(rows, method, budget):
    (r,) = [r for r in rows if r.method == method and r.budget == budget]
    return r


def test_helper_records_are_valid():
    for rec in _records():
        assert validate_record(rec) is rec


def test_score_table_matches_hand_computation():
    rows = tables.score_table(_records(), reps=300)
    # promp at every budget (5 rows) + residual at 10, 20, 30 (no seed has 40 or 50).
    assert [(r.method, r.budget) for r in rows] == \
        [("promp", b) for b in (10, 20, 30, 40, 50)] + [(RES, b) for b in (10, 20, 30)]

    # promp: seeds 0.5, 0.25, 0.75 at every budget. 3 seeds -> nothing trimmed, IQM = mean.
    # std (ddof 1) = sqrt((0 + 0.0625 + 0.0625) / 2) = 0.25. PoI vs itself is not reported.
    for b in (10, 50):
        r = _row(rows, "promp", b)
        assert (r.n_seeds, r.iqm, r.mean, r.std) == pytest.approx((3, 0.5, 0.5, 0.25))
        assert math.isnan(r.poi) and math.isnan(r.poi_ci_low)

    # residual at 10: seeds 0.2, 0.4, 0.0 -> mean 0.2, std sqrt((0 + .04 + .04)/2) = 0.2.
    # PoI vs promp (0.5, 0.25, 0.75): 0.2 beats none, 0.4 beats 0.25, 0.0 none -> 1/9.
    r = _row(rows, RES, 10)
    assert (r.n_seeds, r.iqm, r.mean, r.std) == pytest.approx((3, 0.2, 0.2, 0.2))
    assert r.poi == pytest.approx(1 / 9)
    assert r.baseline == "promp" and r.baseline_seeds == 3

    # residual at 20: 0.6, 0.5, 0.7 -> mean 0.6, std 0.1.
    # PoI: 0.6 beats 0.5, 0.25 (2); 0.5 ties 0.5, beats 0.25 (1.5); 0.7 beats two (2) -> 5.5/9.
    r = _row(rows, RES, 20)
    assert (r.iqm, r.mean, r.std) == pytest.approx((0.6, 0.6, 0.1))
    assert r.poi == pytest.approx(5.5 / 9)

    # residual at 30: only seeds 0 and 2 have it: 0.8, 0.9 -> n 2, mean 0.85,
    # std sqrt(2 * 0.05^2 / 1) = 0.0707; both beat every promp seed -> PoI 1, CI [1, 1].
    r = _row(rows, RES, 30)
    assert (r.n_seeds, r.mean, r.std) == pytest.approx((2, 0.85, math.sqrt(2) * 0.05))
    assert (r.poi, r.poi_ci_low, r.poi_ci_high) == pytest.approx((1.0, 1.0, 1.0))

    for r in rows:
        assert r.iqm_ci_low <= r.iqm <= r.iqm_ci_high
        # The bootstrap can only pick values among the seeds' scores.
        assert r.iqm_ci_low >= 0.0 and r.iqm_ci_high <= 1.0


def test_iqm_trims_with_eight_seeds():
    # Success rates 0.1 .. 0.8 at 10 episodes: cut 2 each end -> mean(.3, .4, .5, .6) = 0.45;
    # an outlier seed at 0.0 instead of 0.1 leaves the IQM unchanged but moves the mean.
    recs = [synthetic_record(method=RES, seed=s, curve=[(10, v)])
            for s, v in enumerate([0.0, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8])]
    (r,) = tables.score_table(recs, budgets=(10,), reps=100)
    assert r.iqm == pytest.approx(0.45)
    assert r.mean == pytest.approx(3.5 / 8)
    assert r.n_seeds == 8 and r.baseline_seeds == 0 and math.isnan(r.poi)


def test_score_table_is_reproducible_and_rows_do_not_depend_on_other_records():
    a = tables.score_table(_records(), reps=200, rng_seed=3)
    assert a == tables.score_table(_records(), reps=200, rng_seed=3)
    # Adding another backend's records adds rows but leaves the pybullet rows as they were.
    b = tables.score_table(_records() + _records("sapien"), reps=200, rng_seed=3)
    assert [r for r in b if r.backend == "pybullet"] == a
    assert {r.backend for r in b} == {"pybullet", "sapien"}


def test_baseline_is_matched_on_the_same_backend():
    recs = [r for r in _records("pybullet") if r["cell"]["method"] == RES] + \
           [r for r in _records("sapien") if r["cell"]["method"] == "promp"]
    rows = tables.score_table(recs, reps=50)
    res = [r for r in rows if r.method == RES]
    assert res and all(math.isnan(r.poi) and r.baseline_seeds == 0 for r in res)


def test_mixed_configurations_are_refused():
    recs = _records() + [synthetic_record(method=RES, seed=5, curve=[(10, 0.1)],
                                          overrides={"method": {"lr": 1e-3}})]
    with pytest.raises(ValueError, match="configurations"):
        tables.score_table(recs, reps=10)


def test_duplicate_seed_is_refused():
    recs = _records() + [synthetic_record(method="promp", seed=0, successes=(1, 1, 1, 1))]
    with pytest.raises(ValueError, match="seed 0 appears in two records"):
        tables.score_table(recs, reps=10)


def test_bad_budgets_are_refused():
    with pytest.raises(ValueError, match="budgets"):
        tables.score_table(_records(), budgets=(10, 2.5))


def test_load_cells_skips_and_reports_corrupt_and_failed_records(tmp_path):
    good = [write_record(tmp_path, r) for r in _records()]
    corrupt = tmp_path / "block-insertion-v1" / "promp" / "pybullet" / "seed9-abc.json"
    corrupt.write_text('{"schema": "resbench.record/1", "status": "o')      # a cut-off write
    failed = write_record(tmp_path, synthetic_record(method=RES, seed=7, status="failed"))
    (tmp_path / ".hidden.json.tmp").write_text("{")                          # a temp file

    recs, skipped = tables.load_cells(tmp_path)
    assert len(recs) == len(good)
    assert {p for p, _ in skipped} == {corrupt, failed}
    reasons = dict(skipped)
    assert "partial JSON" in reasons[corrupt]
    assert "run failed" in reasons[failed] and "boom" in reasons[failed]
    # The loaded records give the same table as the in-memory ones.
    assert tables.score_table(recs, reps=50) == tables.score_table(_records(), reps=50)


def test_load_cells_missing_directory(tmp_path):
    with pytest.raises(FileNotFoundError, match="no results directory"):
        tables.load_cells(tmp_path / "nope")


def test_load_cells_skips_a_record_whose_cell_lacks_fields(tmp_path):
    rec = synthetic_record()
    bad = dict(rec, cell={"task": TASK})
    (tmp_path / "bad.json").write_text(json.dumps(bad))
    write_record(tmp_path, rec)
    recs, skipped = tables.load_cells(tmp_path)
    assert len(recs) == 1 and [p.name for p, _ in skipped] == ["bad.json"]


def test_outputs(tmp_path):
    rows = tables.score_table(_records(), reps=100)
    md = tables.to_markdown(rows)
    lines = md.strip().splitlines()
    assert len(lines) == 2 + len(rows)
    assert "P(> promp)" in lines[0]
    assert f"| {TASK} | {RES} | pybullet | 10 | 3 | 0.20 [" in md
    assert "0.60 ± 0.10" in md and "0.11 [" in md

    p = tables.write_csv(rows, tmp_path / "out" / "table.csv")
    with open(p, newline="") as f:
        got = list(csv.DictReader(f))
    assert len(got) == len(rows)
    assert got[0]["method"] == "promp" and got[0]["poi"] == ""          # NaN -> blank
    assert float(got[-1]["mean"]) == pytest.approx(0.85)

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
    np.testing.assert_allclose(res.x, [10, 20, 30])
    np.testing.assert_allclose(res.iqm, [0.2, 0.6, 0.85])      # < 4 seeds: IQM = mean
    np.testing.assert_array_equal(res.n_seeds, [3, 3, 2])
    assert np.all(res.ci_low <= res.iqm) and np.all(res.iqm <= res.ci_high)
    assert curves["promp"].flat and curves["promp"].iqm[0] == pytest.approx(0.5)


def test_plot_curves_writes_a_png(tmp_path):
    path = plot_curves(_records() + _records("sapien"), tmp_path / "plots" / "curves.png",
                       reps=50)
    data = path.read_bytes()
    assert data.startswith(b"\x89PNG\r\n\x1a\n") and len(data) > 1000
    assert [p.name for p in path.parent.iterdir()] == ["curves.png"]


def test_plot_curves_rejects_an_unknown_metric_and_no_records(tmp_path):
    with pytest.raises(ValueError, match="numeric 'return'"):
        plot_curves(_records(), tmp_path / "x.png", metric="return", reps=10)
    with pytest.raises(ValueError, match="no records"):
        plot_curves([], tmp_path / "x.png")
