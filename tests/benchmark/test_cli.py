"""The ``benchmark`` command line: help, bad input, run/eval/table on short real cells, and a
default that changes between two runs."""

import dataclasses
import json
import os
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

from resbench.cli import build_parser, main
from resbench.results.records import iter_records, load_record

SHORT = ["--set", "task.episode_seconds=1.0", "--set", "method.demos.n=4",
         "--set", "protocol.eval_episodes=2", "--set", "protocol.curve_episodes=1",
         "--set", "protocol.curve_every=1"]
TINY_SAC = ["--set", "method.learning_starts=2", "--set", "method.batch_size=4",
            "--set", "method.net_arch=[16,16]"]
SUBCOMMANDS = [["list"], ["info"], ["run"], ["eval"], ["demos"], ["table"], ["plot"],
               ["sweep"], ["sweep", "plan"], ["sweep", "run"], ["submit"], ["leaderboard"],
               ["leaderboard", "validate"], ["leaderboard", "build"], ["leaderboard", "verify"]]


def _cli(args, cwd, timeout=120):
    env = dict(os.environ, PYTHONWARNINGS="ignore")
    return subprocess.run([sys.executable, "-m", "resbench", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=timeout)


def test_every_subcommand_help_exits_0():
    """Regression: a bare '%' in a help string made `benchmark --help` raise ValueError."""
    for cmd in [[], *SUBCOMMANDS]:
        with pytest.raises(SystemExit) as e:
            build_parser().parse_args([*cmd, "--help"])
        assert e.value.code == 0, cmd


def test_top_level_help_through_the_real_command(tmp_path):
    out = _cli(["--help"], tmp_path)
    assert out.returncode == 0 and "sweep" in out.stdout and not out.stderr


# Bad inputs: (args, a fragment the one-line message must hold). Files under the test's working
# directory: spec_episodes.toml, spec_unknown.toml, spec_ok.toml, spec_badseeds.toml, a_file.
BAD_INPUTS = [
    (["run", "block-insertoin", "promp"], "Did you mean 'block-insertion"),
    (["run", "block-insertion", "prmop"], "Did you mean 'promp'"),
    (["run", "block-insertion", "promp", "--backend", "pybulet"], "Did you mean 'pybullet'"),
    (["run", "block-insertion", "promp", "--episodes", "0"], "--episodes is gone: use "
                                                             "--train-episodes"),
    (["run", "block-insertion", "promp", "--set", "task.clearance=0.5"],
     "clearance 0.5 m must be in (0, 0.02)"),
    (["run", "block-insertion", "promp", "--set", "task.clearence=0.003"],
     "Did you mean clearance"),
    (["run", "block-insertion", "promp", "--set", "clearance=0.003"], "SECTION.FIELD=VALUE"),
    (["run", "block-insertion", "promp", "--set", "task.clearance=abc"],
     "task.clearance: expected a finite number, got 'abc'"),
    (["run", "block-insertion", "promp", "--set", "task.friction=NaN"], "not a finite number"),
    (["run", "block-insertion", "promp", "--set", "env.gravity=1"], "SECTION one of task"),
    (["run", "block-insertion", "promp", "--set", "task.target_x=[0.5]"], "expected 2 values"),
    (["run", "block-insertion", "promp", "--set", "task.target_x=[0.7,0.5]"],
     "low <= high"),
    (["run", "block-insertion", "promp", "--set", "task.gains.translational_stiffness=-5"],
     "translational_stiffness = -5.0 must be > 0"),
    (["run", "block-insertion", "promp", "--set", "task.episode_seconds=0"],
     "episode_seconds = 0.0 must be > 0"),
    (["run", "block-insertion", "promp", "--seeds", "-1"], "is not a seed"),
    (["run", "block-insertion", "promp", "--seeds", "4-2"], "runs backwards"),
    (["run", "block-insertion", "promp", "--seeds", "x"], "'x' is not a seed"),
    (["run", "block-insertion", "promp", "--seeds", "0", "0"], "more than once"),
    (["run", "block-insertion", "promp", "--seeds", "4294967296"], "out of range"),
    (["run", "block-insertion", "promp", "--train-episodes", "5"], "does not train"),
    (["run", "block-insertion", "residual-always"], "give it a budget, --train-episodes N"),
    (["run", "block-insertion", "residual-always", "--train-episodes", "0"], "0 must be >= 1"),
    (["run", "block-insertion", "residual-always", "--train-episodes", "ten"],
     "'ten' is not an integer"),
    (["run", "block-insertion", "promp", "--set", "protocol.eval_episodes=0"],
     "protocol.eval_episodes = 0: must be an integer >= 1"),
    (["run", "block-insertion", "promp", "--set", "protocol.curve_episodes=60"],
     "curve_episodes = 60 must be <= protocol.eval_episodes = 50"),
    (["run", "block-insertion", "promp", "--set", "protocol.seeds=3"], "unknown field 'seeds'"),
    (["run", "block-insertion", "promp", "--set", "method.demos.n=1"], "demos.n = 1"),
    (["run", "block-insertion", "promp", "--set", "method.demos.n=x"], "expected an integer"),
    (["run", "block-insertion", "residual-always", "--train-episodes", "5",
      "--set", "method.batch_size=0"], "batch_size must be > 0"),
    (["run", "block-insertion", "residual-always", "--train-episodes", "5",
      "--set", "method.gate=sometimes"], "expected one of"),
    (["run", "block-insertion", "promp", "--video", "episode.avi"], "must end in .mp4"),
    (["run", "block-insertion", "promp", "--out", "a_file"], "is not a directory"),
    (["eval", "block-insertion", "--policy", "no/such/dir"], "not a checkpoint directory"),
    (["eval", "block-insertion", "--policy", "json:no_such_factory"],
     "has no callable 'no_such_factory'"),
    (["eval", "block-insertion"], "the following arguments are required: --policy"),
    (["table", "no_such_dir"], "no results directory no_such_dir"),
    (["table", ".", "--budgets", "10"], "--budgets is gone"),
    (["plot", ".", "--out", "curves.jpg"], "ending in .png"),
    (["demos", "block-insertion", "--n", "0"], "0 must be >= 1"),
    (["demos", "block-insertion", "--noise", "-1"], "-1 must be a finite number >= 0"),
    (["demos", "block-insertion", "--noise", "inf"], "inf must be a finite number >= 0"),
    (["demos", "block-insertion", "--backend", "pybulet"], "Did you mean 'pybullet'"),
    (["demos", "block-insertion", "--noise", "0.1"], "has no scripted teacher"),
    (["info", "block-insertoin"], "Did you mean"),
    (["sweep", "run", "no_such.toml"], "no such sweep file"),
    (["sweep", "run", "spec_episodes.toml"], "'episodes' is gone: use train_episodes"),
    (["sweep", "run", "spec_unknown.toml"], "unknown sweep key(s) ['methdos']"),
    (["sweep", "plan", "spec_badseeds.toml"], "'a-b' is not a seed"),
    (["sweep", "run", "spec_ok.toml", "--workers", "0"], "0 must be >= 1"),
    (["sweep", "run", "spec_ok.toml", "--timeout", "-3"], "must be a finite number > 0"),
    (["sweep", "run", "spec_ok.toml", "--set", "task.clearance=0.5"], "clearance 0.5 m"),
    (["sweep", "run", "--tasks", "block-insertion", "--methods", "promp", "--backends",
      "pybullet", "--seeds", "0"], "or all of --train-episodes"),
    (["sweep", "plan", "spec_ok.toml", "--methods", "prmop"], "Did you mean 'promp'"),
]


def _bad_input_files(tmp_path):
    ok = 'tasks = ["block-insertion"]\nmethods = ["promp"]\nbackends = ["pybullet"]\n' \
         'seeds = [0]\n'
    files = {"spec_episodes.toml": ok + "episodes = 5\n",
             "spec_unknown.toml": ok + "train_episodes = 5\nmethdos = []\n",
             "spec_badseeds.toml": ok.replace("seeds = [0]", 'seeds = "a-b"') +
             "train_episodes = 5\n",
             "spec_ok.toml": ok + "train_episodes = 5\n", "a_file": "x"}
    for name, text in files.items():
        (tmp_path / name).write_text(text)
    return sorted(p.name for p in tmp_path.rglob("*"))


def _main_in_process(args) -> tuple[int, str, str]:
    """(exit code, stdout, stderr) of ``main(args)`` in this process, as the real command
    would exit (``main``'s return value, or argparse's ``SystemExit``)."""
    import contextlib
    import io
    import warnings
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err), \
            warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            code = main(list(args))
        except SystemExit as e:
            code = e.code if isinstance(e.code, int) else 1
    return code, out.getvalue(), err.getvalue()


def _bad_input_problem(args, fragment, code, stdout, stderr) -> str | None:
    lines = stderr.strip().splitlines()
    if code != 2 or len(lines) != 1 or "Traceback" in stderr or fragment not in stderr \
            or stdout.strip():
        return f"{args}: exit {code}, stderr {stderr!r}"
    return None


def test_bad_inputs_exit_2_with_one_line_and_write_nothing(tmp_path, monkeypatch):
    """Every bad input, through ``main`` in this process (one interpreter start for all)."""
    assert len(BAD_INPUTS) >= 25
    before = _bad_input_files(tmp_path)
    monkeypatch.chdir(tmp_path)
    problems = [_bad_input_problem(args, fragment, *_main_in_process(args))
                for args, fragment in BAD_INPUTS]
    problems = [p for p in problems if p]
    assert not problems, "\n".join(problems)
    assert sorted(p.name for p in tmp_path.rglob("*")) == before, "a bad input wrote a file"


#: One bad input of each kind (argparse's own check, a config value, a sweep file) also through the
#: real command, which must exit as ``main`` does in-process.
REAL_COMMAND_BAD_INPUTS = [b for b in BAD_INPUTS if b[0] in (
    ["eval", "block-insertion"], ["run", "block-insertion", "promp", "--set", "task.clearance=0.5"],
    ["sweep", "run", "spec_unknown.toml"])]


def test_bad_inputs_through_the_real_command_exit_2_with_one_line(tmp_path):
    assert len(REAL_COMMAND_BAD_INPUTS) == 3
    before = _bad_input_files(tmp_path)
    with ThreadPoolExecutor(2) as pool:
        results = list(pool.map(lambda a: _cli(a[0], tmp_path), REAL_COMMAND_BAD_INPUTS))
    problems = [_bad_input_problem(args, fragment, out.returncode, out.stdout, out.stderr)
                for (args, fragment), out in zip(REAL_COMMAND_BAD_INPUTS, results)]
    problems = [p for p in problems if p]
    assert not problems, "\n".join(problems)
    assert sorted(p.name for p in tmp_path.rglob("*")) == before, "a bad input wrote a file"


def test_run_writes_a_valid_record_and_a_rerun_skips_it(tmp_path, capsys):
    args = ["run", "block-insertion", "promp", "--seeds", "0", "--out", str(tmp_path)] + SHORT
    assert main(args) == 0
    out = capsys.readouterr()
    assert "| seed | budget | episodes | success |" in out.out and "mean lateral_mm" in out.out
    [path] = [p for p, _ in iter_records(tmp_path)]
    rec = load_record(path)
    assert rec["cell"]["task"] == "block-insertion-v1" and rec["cell"]["train_episodes"] == 0
    assert rec["engine"] == {"name": "pybullet", "version": "3.2.7"}
    assert rec["spec"]["task"]["config"]["episode_seconds"] == 1.0
    assert all(e["length"] == 10 for e in rec["episodes"]) and len(rec["episodes"]) == 2
    mtime = path.stat().st_mtime_ns
    assert main(args) == 0
    assert "current record exists, skipped" in capsys.readouterr().err
    assert path.stat().st_mtime_ns == mtime


def test_a_changed_default_makes_the_record_stale_and_tables_never_pool(tmp_path, capsys,
                                                                        monkeypatch):
    """Run, change a default (the registered spec's clearance), run again: the second run
    reruns the cell, keeps the old record beside it, and the table shows only the new one;
    a directory holding records of both defaults is refused by the table."""
    from resbench.tasks import registry
    run = ["run", "block-insertion", "promp", "--out", str(tmp_path)] + SHORT
    assert main(run + ["--seeds", "0"]) == 0
    [old] = [p for p, _ in iter_records(tmp_path)]
    old_rec = load_record(old)
    spec = registry["block-insertion-v1"]
    monkeypatch.setitem(registry, "block-insertion-v1",
                        dataclasses.replace(spec, config={"clearance": 0.0025}))
    capsys.readouterr()
    assert main(run + ["--seeds", "0"]) == 0
    err = capsys.readouterr().err
    assert "stale record" in err and "task.config.clearance: 0.002 -> 0.0025" in err
    [new] = [p for p, _ in iter_records(tmp_path)]
    assert new == old                                   # the same request, the same path...
    new_rec = load_record(new)
    assert new_rec["spec_hash"] != old_rec["spec_hash"]           # ...a new record
    kept = list(old.parent.glob(old.name + ".stale-*"))
    assert len(kept) == 1 and json.loads(kept[0].read_text()) == old_rec   # nothing lost
    assert main(["table", str(tmp_path)]) == 0
    table = capsys.readouterr().out
    assert "| 1 × 2 |" in table and new_rec["spec_hash"] not in table  # one record, not two

    # --reuse-stale keeps a stale record instead: flip the default back and reuse.
    monkeypatch.setitem(registry, "block-insertion-v1", spec)
    assert main(run + ["--seeds", "0", "--reuse-stale"]) == 0
    assert "stale record reused" in capsys.readouterr().err
    assert load_record(new) == new_rec

    # Seed 1 under the original default beside seed 0 under the changed one: never pooled.
    assert main(run + ["--seeds", "1"]) == 0
    capsys.readouterr()
    assert main(["table", str(tmp_path)]) == 2
    assert "2 resolved specs" in capsys.readouterr().err


def test_learner_run_then_eval_of_its_checkpoint_on_the_other_engine(tmp_path, capsys):
    out = tmp_path / "runs"
    assert main(["run", "block-insertion", "residual-variance-gate", "--train-episodes", "2",
                 "--out", str(out)] + SHORT + TINY_SAC) == 0
    [rec_path] = [p for p, _ in iter_records(out)]
    rec = load_record(rec_path)
    assert [p["train_episodes"] for p in rec["curve"]] == [0, 1, 2]
    ckpt = Path(rec["extra"]["checkpoint"])
    assert (ckpt / "policy.json").exists() and list((out / ".work").rglob("*.safetensors"))
    capsys.readouterr()
    # The same policy, re-evaluated on pybullet, reproduces the run's own score episode by
    # episode; on sapien it is a cross-engine evaluation.
    proto = [a for a in SHORT if a.startswith("protocol.") or a.startswith("task.")]
    sets = [x for a in proto for x in ("--set", a)]
    assert main(["eval", "block-insertion", "--policy", str(rec_path), "--out", str(out)]
                + sets) == 0
    same = load_record(next(p for p, r in iter_records(out)
                            if r["cell"]["method"] == "residual-variance-gate@pybullet"))
    assert [(e["seed"], e["success"], e["return"]) for e in same["episodes"]] == \
        [(e["seed"], e["success"], e["return"]) for e in rec["episodes"]]
    assert main(["eval", "block-insertion", "--policy", str(ckpt), "--backend", "sapien",
                 "--out", str(out), "--workers", "2"] + sets) == 0
    # a residual-SAC policy keeps state (its gate and previous action): --workers falls back
    said = capsys.readouterr()
    assert "not stateless" in said.out + said.err
    cross = [r for _, r in iter_records(out) if r["cell"]["backend"] == "sapien"]
    assert cross[0]["extra"]["eval_workers"] == 0
    assert len(cross) == 1 and cross[0]["spec"]["method"]["config"]["policy"]["trained"][
        "trained_on"] == "pybullet"
    assert [e["seed"] for e in cross[0]["episodes"]] == [e["seed"] for e in rec["episodes"]]
    capsys.readouterr()
    assert main(["table", str(out)]) == 0
    assert "residual-variance-gate@pybullet | sapien" in capsys.readouterr().out


def test_eval_of_a_users_python_policy(tmp_path, capsys, monkeypatch):
    (tmp_path / "my_policy.py").write_text(
        "import numpy as np\n"
        "def make(env):\n"
        "    assert env.action_space.shape == (7,)\n"
        "    def policy(obs, step):\n"
        "        return np.concatenate([obs[:3], obs[3:7]])   # hold the start pose\n"
        "    return policy\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    out = tmp_path / "runs"
    assert main(["eval", "block-insertion", "--policy", "my_policy:make", "--seeds", "0-1",
                 "--out", str(out), "--set", "task.episode_seconds=1.0",
                 "--set", "protocol.eval_episodes=2", "--set", "protocol.curve_episodes=1"]) == 0
    recs = [r for _, r in iter_records(out)]
    assert [r["cell"]["method"] for r in recs] == ["policy-my-policy.make"] * 2
    assert all(not e["success"] for r in recs for e in r["episodes"])   # holding never inserts
    assert recs[0]["spec"]["method"]["config"]["policy"]["source_sha256"]


def test_demos_command_writes_npz_and_json(tmp_path, capsys):
    assert main(["demos", "block-insertion", "--n", "3", "--out", str(tmp_path)]) == 0
    npz = list(tmp_path.glob("*.npz"))
    meta = json.loads(next(tmp_path.glob("*.json")).read_text())
    assert len(npz) == 1 and meta["n"] == 3 and meta["task"] == "block-insertion-v1"


def test_python_dash_m_resbench_works(tmp_path):
    out = _cli(["list"], tmp_path, timeout=60)
    assert out.returncode == 0 and "block-insertion-v1" in out.stdout


def test_sweep_of_real_cells_then_table_with_both_seed_forms(tmp_path, capsys):
    spec = tmp_path / "sweep.toml"
    spec.write_text(
        'tasks = ["block-insertion"]\nmethods = ["promp"]\nbackends = ["pybullet"]\n'
        'seeds = "0-1"\ntrain_episodes = 5\n'
        '[overrides.task]\nepisode_seconds = 1.0\n[overrides.method.demos]\nn = 4\n'
        '[overrides.protocol]\neval_episodes = 2\ncurve_episodes = 1\n')
    out = tmp_path / "runs"
    assert main(["sweep", "run", str(spec), "--out", str(out), "--workers", "2"]) == 0
    records = sorted(p for p, _ in iter_records(out))
    assert [p.parent.name for p in records] == ["pybullet", "pybullet"]
    assert all(load_record(p)["cell"]["train_episodes"] == 0 for p in records)  # fixed method
    capsys.readouterr()
    assert main(["table", str(out)]) == 0
    assert "| block-insertion-v1 | promp | pybullet | 0 | 2 × 2 |" in capsys.readouterr().out
    assert main(["sweep", "plan", str(spec), "--out", str(out), "--seeds", "0", "1"]) == 0
    assert "2 of 2 cells have current records; 0 to run" in capsys.readouterr().out
    # `run` takes the same seed forms and finds the sweep's records
    assert main(["run", "block-insertion", "promp", "--seeds", "0-1", "--out", str(out),
                 "--set", "task.episode_seconds=1.0", "--set", "method.demos.n=4",
                 "--set", "protocol.eval_episodes=2", "--set", "protocol.curve_episodes=1"]) == 0
    assert capsys.readouterr().err.count("current record exists, skipped") == 2


def test_video_of_one_episode_on_pybullet(tmp_path):
    import cv2
    video = tmp_path / "ep.mp4"
    assert main(["run", "block-insertion", "promp", "--seeds", "0",
                 "--out", str(tmp_path / "runs"), "--video", str(video)] + SHORT) == 0
    cap = cv2.VideoCapture(str(video))
    frames = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
    ok, frame = cap.read()
    cap.release()
    assert frames == 11 and ok and frame.std() > 5  # reset frame + 10 steps, not a blank image
