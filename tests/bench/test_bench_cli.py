"""``benchmark bench …`` on the command line: every subcommand's help, and bad input answered
with one line and exit 2 before anything is measured or written."""

from __future__ import annotations

import contextlib
import io
import subprocess
import sys

import pytest

from resbench.cli import build_parser, main

SUBCOMMANDS = ["env-speed", "eval-speed", "hand-task", "ppo-cost", "solver-iterations"]

BAD_INPUTS = [
    (["bench"], "the following arguments are required: bench_command"),
    (["bench", "env-speeed"], "invalid choice: 'env-speeed'"),
    (["bench", "env-speed", "--repeats", "0"], "0 must be >= 1"),
    (["bench", "env-speed", "--seconds", "-1"], "-1 must be a finite number > 0"),
    (["bench", "env-speed", "--engines", "pybulet"], "invalid choice: 'pybulet'"),
    (["bench", "env-speed", "--motion", "walk"], "invalid choice: 'walk'"),
    (["bench", "eval-speed", "--episodes", "0"], "0 must be >= 1"),
    (["bench", "eval-speed", "--envs-per-worker", "1", "x"], "'x' is not an integer"),
    (["bench", "eval-speed", "--tasks", "trigger-levr"], "Did you mean 'trigger-lever"),
    (["bench", "eval-speed", "--tasks", "block-insertion"], "give a saved policy with --policy"),
    (["bench", "eval-speed", "--tasks", "trigger-lever", "--policy", "no/such/dir"],
     "not a checkpoint directory"),
    (["bench", "hand-task", "--backend", "sapien"], "the following arguments are required: task"),
    (["bench", "hand-task", "trigger-lever"], "the following arguments are required: --backend"),
    (["bench", "hand-task", "trigger-levr", "--backend", "sapien"], "Did you mean"),
    (["bench", "hand-task", "trigger-lever", "--backend", "sapien", "--episodes", "0"],
     "0 must be >= 1"),
    (["bench", "hand-task", "trigger-lever", "--backend", "sapien", "--skip-teacher",
      "--out", "nothing_here"], "--skip-teacher keeps rows of an existing result file"),
    (["bench", "ppo-cost", "--steps", "0"], "0 must be >= 1"),
    (["bench", "solver-iterations", "trigger-lever", "--backend", "sapien", "--learner",
      "--iterations", "4", "--seeds", "100"], "pairs at least 3 seeds"),
    (["bench", "ppo-cost", "--set", "task.sapien_solver_iterations=4"], "--set is for --split"),
    (["bench", "solver-iterations", "trigger-lever", "--backend", "sapien", "--iterations", "20",
      "4", "20"], "each count once"),
    (["bench", "solver-iterations", "trigger-lever", "--backend", "sapien", "--iterations", "0"],
     "0 must be >= 1"),
    (["bench", "ppo-cost", "--seed", "-1"], "-1 must be >= 0"),
    (["bench", "ppo-cost", "--workers", "0"], "0 must be >= 1"),
    (["bench", "ppo-cost", "--tasks", "write-on-papr"], "Did you mean 'write-on-paper"),
]


def _main(args: list[str]) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main(args)
        except SystemExit as e:
            code = e.code
    return code, out.getvalue(), err.getvalue()


@pytest.mark.parametrize("cmd", [[], *([c] for c in SUBCOMMANDS)], ids=lambda c: " ".join(c))
def test_help_exits_0(cmd):
    with pytest.raises(SystemExit) as e, contextlib.redirect_stdout(io.StringIO()) as out:
        build_parser().parse_args(["bench", *cmd, "--help"])
    assert e.value.code == 0
    assert "usage: benchmark bench" in out.getvalue()


def test_bad_inputs_exit_2_with_one_line_and_write_nothing(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    problems = []
    for args, fragment in BAD_INPUTS:
        code, out, err = _main(args)
        lines = err.strip().splitlines()
        if code != 2 or len(lines) != 1 or fragment not in err or "Traceback" in err \
                or out.strip() or not lines[0].startswith("benchmark"):
            problems.append(f"{args}: exit {code}, stdout {out!r}, stderr {err!r}")
    assert not problems, "\n".join(problems)
    assert not list(tmp_path.iterdir()), "a bad input wrote a file"


def test_bench_is_on_the_real_command_and_its_help_imports_no_engine_or_torch():
    code = ("import sys; from resbench.cli import build_parser\n"
            "try:\n    build_parser().parse_args(['bench', 'hand-task', '--help'])\n"
            "except SystemExit as e:\n    assert e.code == 0\n"
            "bad = [m for m in ('pybullet', 'sapien', 'torch', 'mani_skill', 'pinocchio') "
            "if m in sys.modules]\nprint('IMPORTED', bad)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert "benchmark bench hand-task" in out.stdout and "IMPORTED []" in out.stdout


def test_a_task_without_a_teacher_or_reference_controller_is_refused(monkeypatch):
    """Block insertion runs its reference controller; without one it would be refused, in one
    line, before anything is built."""
    from resbench.bench import solver_iterations
    monkeypatch.setattr(solver_iterations, "REFERENCE_TEACHERS", {})
    code, out, err = _main(["bench", "solver-iterations", "block-insertion", "--backend",
                            "pybullet"])
    assert code == 2 and out == "" and "no scripted teacher or reference controller" in err
    assert len(err.strip().splitlines()) == 1
