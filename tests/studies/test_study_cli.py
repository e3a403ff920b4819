"""``benchmark study``: the command dispatches through a study's hooks, with no branch for any
particular study; its messages and exit codes."""

from __future__ import annotations

import inspect

import pytest

import study_helpers
from resbench import cli, studies
from resbench.cli import main


def test_cli_lists_studies_and_refuses_unknown_ones(capsys, tmp_path):
    assert main(["study", "list"]) == 0
    out = capsys.readouterr().out
    assert "uncertainty:" in out and "noise 0.005" in out
    assert "5 seeds, 50 training episodes a run" in out and "3 seeds, 200000 env steps" in out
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
