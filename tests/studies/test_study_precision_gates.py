"""The block-insertion study's precision table (read from the metrics the records already
carry) and the gate-sensitivity study's thresholds and figure."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from resbench import studies
from resbench.studies.analyses import gate_sensitivity as gs
from resbench.studies.analyses import precision as pr

ROOT = Path(__file__).resolve().parents[2]


def _rec(metrics: list[tuple[float, float, float]], success: list[bool]) -> dict:
    return {"cell": {"task": "block-insertion-v1", "method": "m", "seed": 0},
            "spec": {"task": {"config": {"hole_depth": 0.04}}},
            "episodes": [{"success": ok, "metrics": {"pos_error_mm": p, "lateral_mm": lat,
                                                      "depth_mm": d}}
                         for (p, lat, d), ok in zip(metrics, success)]}


def test_the_axial_part_is_the_height_above_the_hole_s_bottom():
    e = pr.final_errors(_rec([(5.0, 3.0, 36.0), (1.0, 1.0, 40.0)], [False, True]))
    assert e["axial_mm"].tolist() == pytest.approx([4.0, 0.0])
    assert e["lateral_mm"].tolist() == [3.0, 1.0] and e["success"].tolist() == [False, True]


def test_the_summary_pools_the_seeds_and_keeps_the_successes_apart():
    a = _rec([(1.0, 1.0, 40.0), (2.0, 1.5, 39.0), (40.0, 10.0, 1.0)], [True, True, False])
    b = _rec([(3.5, 2.0, 37.0)], [False])
    s = pr.summarise([a, b])
    assert (s["episodes"], s["successes"]) == (4, 2)
    assert s["pos_error_mm"]["median"] == pytest.approx(2.75)
    assert s["pos_error_mm"]["median_success"] == pytest.approx(1.5)
    assert s["within_3mm"] == 0.5
    assert pr.summarise([b])["lateral_mm"]["median_success"] is None


def test_a_record_of_another_task_is_refused_naming_the_metrics():
    rec = _rec([(1.0, 1.0, 40.0)], [True])
    del rec["episodes"][0]["metrics"]["depth_mm"]
    with pytest.raises(ValueError, match="depth_mm"):
        pr.final_errors(rec)


def test_the_committed_study_records_carry_what_the_precision_table_needs():
    recs = [json.loads(p.read_text()) for p in
            (ROOT / "results/studies/block-insertion/block-insertion-v1").glob("*/*/*.json")]
    assert recs
    for rec in recs:
        e = pr.final_errors(rec)
        # ‖(lateral, axial)‖ is the position error: the three are one decomposition
        assert np.allclose(np.hypot(e["lateral_mm"], e["axial_mm"]), e["pos_error_mm"],
                           atol=1e-6)


def test_the_gate_arms_name_their_thresholds_in_the_axis_units():
    st = studies.get_study("gate-sensitivity")
    got = [gs.threshold_of(a) for a in st.arms]
    assert got == [("gate_radius", pytest.approx(v)) for v in (1, 2, 5, 10)] + \
        [("gate_eps", pytest.approx(v)) for v in (1, 3, 10)]
    with pytest.raises(ValueError, match="no gate threshold"):
        gs.threshold_of(studies.Arm("x", "t", "m"))


def test_the_sweep_figure_is_written(tmp_path):
    pts = [{"arm": f"d{r}", "field": "gate_radius", "threshold": r, "iqm": 0.5, "ci_low": 0.4,
            "ci_high": 0.6, "per_seed": [0.4, 0.6], "gated_fraction": 0.1 * r}
           for r in (1, 2, 5, 10)]
    pts.append({"arm": "v3", "field": "gate_eps", "threshold": 3.0, "iqm": 0.7, "ci_low": 0.6,
                "ci_high": 0.8, "per_seed": [0.7], "gated_fraction": None})
    path = gs.plot_sensitivity(pts, "sapien", tmp_path / "sweep.png")
    assert path.stat().st_size > 1000
