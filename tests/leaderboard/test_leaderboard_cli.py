"""The leaderboard commands through a local parser (the main CLI adds them with
``add_leaderboard_parsers``): exit codes, one-line usage errors, the verify slot."""

from __future__ import annotations

import argparse
import json
import subprocess
import sys

import pytest

from helpers import write_record
from resbench.args import OneLineParser, UsageError
from resbench.leaderboard.cli import add_leaderboard_parsers


def make_parser(verify_cmd=None) -> argparse.ArgumentParser:
    p = OneLineParser(prog="benchmark")
    sub = p.add_subparsers(dest="command", required=True, parser_class=OneLineParser)
    add_leaderboard_parsers(sub, verify_cmd=verify_cmd)
    return p


def run(argv, verify_cmd=None) -> int:
    args = make_parser(verify_cmd).parse_args([str(a) for a in argv])
    return args.func(args)


@pytest.fixture
def runs(tmp_path, learner_records, checkpoint):
    root = tmp_path / "runs"
    for r in learner_records:
        write_record(root, dict(r, extra={"checkpoint": str(checkpoint[r["cell"]["seed"]])}))
    return root


def test_submit_validate_build(tmp_path, runs, capsys):
    out = tmp_path / "subs" / "me" / "submission.json"
    assert run(["submit", runs, "--method-name", "Residual <SAC>", "--description", "mine",
                "--link", "https://example.org/a", "--link", "http://example.org/b",
                "--policies", "--out", out]) == 0
    assert capsys.readouterr().out.strip() == str(out)
    data = json.loads(out.read_text())
    assert data["method"]["links"] == ["https://example.org/a", "http://example.org/b"]
    for s in data["seeds"]:
        assert {f["name"] for f in s["artifact"]["files"]} == \
            {p.name for p in (out.parent / f"seed-{s['seed']}").iterdir()}
    assert run(["leaderboard", "validate", out]) == 0
    assert "every seed's residual-sac policy" in capsys.readouterr().out
    # the retired --artifact still works (as --policies), saying so
    old = tmp_path / "old" / "submission.json"
    rec = next(runs.rglob("seed0-*.json"))
    assert run(["submit", runs, "--method-name", "M", "--artifact", rec, "--out", old]) == 0
    assert "--artifact is deprecated" in capsys.readouterr().err
    assert json.loads(old.read_text())["seeds"][3]["artifact"] is not None
    site = tmp_path / "site"
    assert run(["leaderboard", "build", tmp_path / "subs", "--out", site]) == 0
    assert capsys.readouterr().out.strip() == str(site / "index.html")
    assert json.loads((site / "board.json").read_text())["rows"][0]["method"] == "Residual <SAC>"


def test_validate_lists_every_problem_and_exits_2(tmp_path, runs, capsys):
    out = tmp_path / "s.json"
    assert run(["submit", runs, "--method-name", "M", "--out", out]) == 0
    data = json.loads(out.read_text())
    data["seeds"][2]["episodes"][3]["success"] = "yes"
    data["seeds"][0]["seed"] = -1
    data["unknown"] = 1
    out.write_text(json.dumps(data))
    capsys.readouterr()
    assert run(["leaderboard", "validate", out]) == 2
    err = capsys.readouterr().err.splitlines()
    assert f"{out}: seeds[2].episodes[3].success: Input should be a valid boolean (got 'yes')" \
        in err
    assert any(line.startswith(f"{out}: seeds[0].seed: ") for line in err)
    assert any(line.startswith(f"{out}: unknown: ") for line in err)
    assert err[-1] == f"{out}: invalid (3 problems)"


def test_validate_of_a_missing_or_broken_file(tmp_path, capsys):
    assert run(["leaderboard", "validate", tmp_path / "none.json"]) == 2
    assert "no such file" in capsys.readouterr().err
    (tmp_path / "x.json").write_bytes(b"\xff")
    assert run(["leaderboard", "validate", tmp_path / "x.json"]) == 2


@pytest.mark.parametrize("argv, words", [
    (["submit", "{runs}", "--method-name", "M", "--out", "{tmp}/s.txt"], ".json file"),
    (["submit", "{tmp}/nothing", "--method-name", "M", "--out", "{tmp}/s.json"],
     "no results directory"),
    (["submit", "{runs}", "--method-name", "M", "--link", "javascript:x", "--out",
      "{tmp}/s.json"], "method.links[0]"),
    (["submit", "{tmp}/bare", "--method-name", "M", "--policies", "--out", "{tmp}/s.json"],
     "names no saved policy"),
    (["leaderboard", "build", "{tmp}/nothing", "--out", "{tmp}/site"], "no submissions folder"),
    (["leaderboard", "build", "{tmp}", "--out", "{tmp}/site", "--verifications",
      "{tmp}/none.json"], "no such file"),
])
def test_bad_input_raises_a_one_line_usage_error(tmp_path, runs, argv, words,
                                                 learner_records):
    for r in learner_records:                             # records that name no checkpoint
        write_record(tmp_path / "bare", r)
    argv = [a.format(runs=runs, tmp=tmp_path) for a in argv]
    with pytest.raises(UsageError) as e:
        run(argv)
    assert words in str(e.value) and "\n" not in str(e.value)


def test_submit_refuses_failed_records_in_the_folder(tmp_path, runs):
    from helpers import synthetic_record
    write_record(runs, synthetic_record(method="residual-always", seed=9, status="failed",
                                        successes=(True,) * 4, curve=[(0, 0.0), (10, 1.0)]))
    with pytest.raises(UsageError, match="run failed"):
        run(["submit", runs, "--method-name", "M", "--out", tmp_path / "s.json"])
    assert not (tmp_path / "s.json").exists()


def test_parser_errors_are_one_line(capsys):
    with pytest.raises(SystemExit) as e:
        make_parser().parse_args(["submit", "runs", "--out", "x.json"])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--method-name" in err


def test_verify_slot():
    with pytest.raises(SystemExit):
        make_parser().parse_args(["leaderboard", "verify", "x.json"])

    def add_verify(p):
        p.add_argument("file")
        p.set_defaults(func=lambda args: 7)
    assert run(["leaderboard", "verify", "x.json"], verify_cmd=add_verify) == 7
    with pytest.raises(TypeError):
        make_parser(verify_cmd="not callable")


def test_main_cli_wiring():
    """``python -m resbench leaderboard --help`` works once ``benchmark/cli.py`` calls
    ``add_leaderboard_parsers(sub)``; until then this test says so and skips."""
    from resbench.cli import build_parser
    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    if "leaderboard" not in sub.choices:
        pytest.skip("benchmark/cli.py does not call add_leaderboard_parsers(sub) yet")
    r = subprocess.run([sys.executable, "-m", "resbench", "leaderboard", "--help"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and "validate" in r.stdout and "build" in r.stdout
