"""``benchmark study``: the command dispatches through a study's hooks, with no branch for any
particular study; its messages and exit codes."""

from __future__ import annotations

import dataclasses
import inspect

import pytest

import study_helpers
from resbench import cli, studies
from resbench.cli import main


def test_cli_lists_studies_and_refuses_unknown_ones(capsys, tmp_path):
    assert main(["study", "list"]) == 0
    out = capsys.readouterr().out
    assert "uncertainty:" in out and "noise 0.005" in out
    assert "5 seeds, 50 training episodes a run" in out and "5 seeds, 200000 env steps" in out
    assert "transfer" not in out                 # its runs are block-insertion's
    assert main(["study", "uncertanity", "--backend", "sapien"]) == 2
    assert "Did you mean uncertainty" in capsys.readouterr().err
    assert main(["study", "uncertainty"]) == 2
    assert "give --backend pybullet or --backend sapien" in capsys.readouterr().err
    assert main(["study", "uncertainty", "--backend", "physx"]) == 2
    assert main(["study", "transfer", "--table-only", "--out", str(tmp_path)]) == 2
    assert "run `benchmark study transfer" in capsys.readouterr().err


def test_analysis_only_is_refused_for_a_study_without_one(capsys, tmp_path):
    assert main(["study", "noise", "--backend", "pybullet", "--analysis-only",
                 "--out", str(tmp_path)]) == 2
    assert capsys.readouterr().err.strip() == (
        "benchmark: error: --analysis-only is for the consistency study (its t-SNE analysis); "
        "noise has no analysis step")


@pytest.fixture
def hooked(monkeypatch):
    monkeypatch.setitem(studies.STUDIES, "hooked", study_helpers.HOOKED)
    study_helpers.CALLS.clear()
    yield study_helpers.CALLS


def test_the_command_runs_a_studys_hooks_in_order(hooked, capsys, tmp_path):
    assert main(["study", "hooked", "--out", str(tmp_path), "--seeds", "0-2",
                 "--workers", "3"]) == 0
    assert hooked == [("analysis", "hooked", None), ("run", "hooked", None, (0, 1, 2), 3),
                      ("table", "hooked", None)]
    out, err = capsys.readouterr()
    assert out == "analysis markdown\ntable markdown\n"
    assert err == "hooked: ran\nhooked: table written\n"


def test_table_only_and_analysis_only_run_one_step(hooked, capsys, tmp_path):
    assert main(["study", "hooked", "--backend", "sapien", "--table-only",
                 "--out", str(tmp_path)]) == 0
    assert hooked == [("table", "hooked", "sapien")]
    hooked.clear()
    assert main(["study", "hooked", "--analysis-only", "--out", str(tmp_path)]) == 0
    assert hooked == [("analysis", "hooked", None)]
    assert capsys.readouterr().err.endswith(f"analysis in {tmp_path / 'hooked'}\n")


def test_the_refusal_names_every_study_with_an_analysis(hooked, capsys, tmp_path):
    assert main(["study", "noise", "--backend", "pybullet", "--analysis-only",
                 "--out", str(tmp_path)]) == 2
    assert "the consistency study (its t-SNE analysis), the hooked study (its toy analysis)" \
        in capsys.readouterr().err


def test_the_command_names_no_study():
    source = inspect.getsource(cli.cmd_study)
    assert not [name for name in studies.STUDIES if f'"{name}"' in source]


def test_study_all_runs_each_study_in_turn_and_adds_up_its_wall_time(hooked, capsys, tmp_path,
                                                                      monkeypatch):
    """``study all --backend B``: every study of ``studies.ALL`` that runs on B, in order, each
    as on its own; the log keeps every run's wall time with the machine's speed and load, and a
    second run adds to it (an interrupted ``all`` resumes study by study)."""
    import json
    monkeypatch.setattr(studies, "ALL", ("hooked", "pybullet-only", "hooked-again"))
    monkeypatch.setitem(studies.STUDIES, "hooked-again", dataclasses.replace(
        study_helpers.HOOKED, name="hooked-again"))
    monkeypatch.setitem(studies.STUDIES, "pybullet-only", dataclasses.replace(
        study_helpers.HOOKED, name="pybullet-only", backends=("pybullet",)))
    monkeypatch.setattr(cli, "_machine_speed", lambda b: {"env_steps_per_s": 123.0})
    for _ in range(2):
        assert main(["study", "all", "--backend", "sapien", "--out", str(tmp_path)]) == 0
    assert [c[:2] for c in hooked if c[0] == "run"] == [("run", "hooked"),
                                                        ("run", "hooked-again")] * 2
    log = json.loads((tmp_path / "all-sapien.json").read_text())
    assert set(log["studies"]) == {"hooked", "hooked-again"}
    assert [m["env_steps_per_s"] for m in log["machine"]] == [123.0, 123.0]
    runs = log["studies"]["hooked"]["runs"]
    assert len(runs) == 2 and all(r["exit"] == 0 and r["wall_s"] >= 0 for r in runs)
    assert log["wall_s_total"] == pytest.approx(
        sum(r["wall_s"] for e in log["studies"].values() for r in e["runs"]))
    assert "pybullet-only: not run on sapien" in capsys.readouterr().err
