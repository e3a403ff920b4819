"""Sweeps: spec expansion, planning, resume, failure isolation, SIGKILL, local vs Ray."""

from __future__ import annotations

import argparse
import io
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from fake_cells import make_record
from resbench.executors import ExecutorError, LocalExecutor, RayExecutor, check_cell_fn
from resbench.records import load_record, record_path, write_json_atomic
from resbench.sweep import (Progress, SweepError, SweepSpec, add_sweep_parser, expand, find_non_finite,
                            plan, run_sweep, spec_from_args, sweep_lock)

HERE = Path(__file__).resolve().parent

SPEC_TOML = """
tasks = ["block-insertion-v1", "lever-pull-v1"]
methods = ["promp", "residual-always"]
backends = ["pybullet"]
seeds = [0, 1, 2]
episodes = 4

[overrides.task]
position_noise_mm = 5.0
"""


def small_spec(methods=("ok",), seeds=(0, 1), tasks=("t-v1",)) -> SweepSpec:
    return SweepSpec(tasks=tasks, methods=methods, backends=("pybullet",), seeds=seeds,
                     episodes=3)


def parse(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    add_sweep_parser(parser.add_subparsers(dest="command"))
    return parser.parse_args(argv)


def strip_times(rec: dict) -> dict:
    return {k: v for k, v in rec.items() if k not in ("wall_time_s", "created")}


# ----------------------------------------------------------------------------- spec


def test_toml_spec_expands_to_the_product_in_order(tmp_path):
    f = tmp_path / "sweep.toml"
    f.write_text(SPEC_TOML)
    cells = expand(SweepSpec.from_toml(f))
    assert len(cells) == 2 * 2 * 1 * 3
    assert [(c.task, c.method, c.seed) for c in cells[:4]] == [
        ("block-insertion-v1", "promp", 0), ("block-insertion-v1", "promp", 1),
        ("block-insertion-v1", "promp", 2), ("block-insertion-v1", "residual-always", 0)]
    assert all(c.episodes == 4 and c.backend == "pybullet" for c in cells)
    assert all(c.overrides == {"task": {"position_noise_mm": 5.0}} for c in cells)
    # the config hash ignores the seed only
    assert len({c.config_hash for c in cells}) == 4
    assert len({c.key for c in cells}) == 12


def test_unknown_key_names_the_valid_ones(tmp_path):
    f = tmp_path / "sweep.toml"
    f.write_text("engines = ['sapien']\n" + SPEC_TOML)
    with pytest.raises(SweepError, match=r"unknown sweep keys \['engines'\]; valid keys: "
                                         r"\['tasks', 'methods', 'backends'"):
        SweepSpec.from_toml(f)


@pytest.mark.parametrize("change, match", [
    ({"seeds": [0, -1]}, "non-negative"),
    ({"seeds": 3}, "list of integers"),
    ({"seeds": [1, 1]}, "more than once"),
    ({"tasks": "block-insertion-v1"}, "non-empty list"),
    ({"episodes": 0}, "positive integer"),
    ({"overrides": {"env": {}}}, r"unknown overrides sections \['env'\]"),
])
def test_bad_specs_say_what_is_wrong(change, match):
    d = {"tasks": ["a-v1"], "methods": ["m"], "backends": ["pybullet"], "seeds": [0],
         "episodes": 2, **change}
    with pytest.raises(SweepError, match=match):
        SweepSpec.from_dict(d)


def test_resolve_hook_maps_aliases_and_dedupes():
    spec = small_spec(tasks=("lever", "lever-v2"), seeds=(0,))
    cells = expand(spec, resolve=lambda t: t if t.endswith("-v2") else t + "-v2")
    assert [c.task for c in cells] == ["lever-v2"]


def test_flags_replace_file_keys(tmp_path):
    f = tmp_path / "sweep.toml"
    f.write_text(SPEC_TOML)
    args = parse(["sweep", "plan", str(f), "--seeds", "0-1,5", "--methods", "promp",
                  "--override", "method.lr=0.001", "--override", "task.name=abc"])
    spec = spec_from_args(args)
    assert spec.seeds == (0, 1, 5) and spec.methods == ("promp",)
    assert spec.tasks == ("block-insertion-v1", "lever-pull-v1")
    assert spec.overrides == {"task": {"position_noise_mm": 5.0, "name": "abc"},
                              "method": {"lr": 0.001}}
    args = parse(["sweep", "plan", "--tasks", "a-v1", "--methods", "m", "--backends", "pybullet",
                  "--seeds", "0", "--episodes", "3"])
    assert len(expand(spec_from_args(args))) == 1
    with pytest.raises(SweepError, match="give a sweep FILE, or all of"):
        spec_from_args(parse(["sweep", "plan", "--tasks", "a-v1"]))


def test_find_non_finite_names_the_field():
    assert find_non_finite({"a": [1.0, {"b": float("nan")}]}) == "a[1].b"
    assert find_non_finite({"a": float("inf")}) == "a"
    assert find_non_finite({"a": [1, 2.5, "nan", None]}) is None


def test_cell_fn_must_exist():
    with pytest.raises(ExecutorError, match="'module:attr'"):
        check_cell_fn("fake_cells.ok_cell")
    with pytest.raises(ExecutorError, match="cannot find module 'no_such_mod'"):
        check_cell_fn("no_such_mod:fn")


# ----------------------------------------------------------------------------- plan / resume


def test_plan_reports_done_missing_corrupt_failed(tmp_path, capsys):
    spec = small_spec(seeds=(0, 1, 2, 3))
    cells = expand(spec)
    write_json_atomic(record_path(tmp_path, cells[0]), make_record(cells[0]))
    p = record_path(tmp_path, cells[1])
    p.write_text(json.dumps(make_record(cells[1]))[:-40])  # a partial write
    rec = make_record(cells[2])
    rec.update(status="failed", episodes=[], success_rate=0.0,
               error={"type": "RuntimeError", "message": "boom", "traceback": ""})
    write_json_atomic(record_path(tmp_path, cells[2]), rec)
    assert [s for _, s in plan(spec, tmp_path)] == ["done", "corrupt", "failed", "missing"]

    # a valid record of another cell at this cell's path is corrupt too
    write_json_atomic(record_path(tmp_path, cells[3]), make_record(cells[0]))
    assert plan(spec, tmp_path)[3][1] == "corrupt"

    f = tmp_path / "s.toml"
    f.write_text('tasks=["t-v1"]\nmethods=["ok"]\nbackends=["pybullet"]\nseeds=[0,1,2,3]\n'
                 'episodes=3\n')
    args = parse(["sweep", "plan", str(f), "--out", str(tmp_path)])
    assert args.func(args) == 0
    out = capsys.readouterr().out
    assert "1 of 4 cells have valid records; 3 to run (0 missing, 1 failed, 2 corrupt)" in out
    assert "holds the record of another cell" in out


def test_run_skips_done_and_reruns_corrupt_and_failed(tmp_path):
    spec = small_spec(seeds=(0, 1, 2))
    ex = LocalExecutor(2)
    res = run_sweep(spec, tmp_path, ex, cell_fn="fake_cells:ok_cell")
    assert (res.ran, res.ok, res.n_failed) == (3, 3, 0)
    cells = expand(spec)
    paths = [record_path(tmp_path, c) for c in cells]
    created = [p.stat().st_mtime_ns for p in paths]

    res = run_sweep(spec, tmp_path, ex, cell_fn="fake_cells:ok_cell")
    assert (res.skipped, res.ran) == (3, 0)
    assert [p.stat().st_mtime_ns for p in paths] == created

    paths[0].write_text("{\"schema\": \"resbench.rec")  # truncated
    rec = json.loads(paths[1].read_text())
    rec.update(status="failed", episodes=[], success_rate=0.0,
               error={"type": "Timeout", "message": "slow", "traceback": ""})
    write_json_atomic(paths[1], rec)
    stale = paths[2].parent / f".{paths[2].name}.abc123.tmp"
    stale.write_text("{")
    res = run_sweep(spec, tmp_path, ex, cell_fn="fake_cells:ok_cell")
    assert (res.skipped, res.ran, res.rerun_corrupt, res.rerun_failed) == (1, 2, 1, 1)
    assert [load_record(p)["status"] for p in paths] == ["ok"] * 3
    assert paths[2].stat().st_mtime_ns == created[2]
    assert not stale.exists()


def test_failures_are_recorded_and_the_sweep_goes_on(tmp_path, capsys):
    spec = small_spec(methods=("ok", "raise", "nan", "sleep", "crash", "invalid"), seeds=(0,))
    t0 = time.monotonic()
    res = run_sweep(spec, tmp_path, LocalExecutor(2), cell_fn="fake_cells:by_method",
                    timeout_s=1.0)
    assert time.monotonic() - t0 < 20
    assert res.n_failed == 5 and res.ok == 1
    errors = {}
    for c in expand(spec):
        rec = load_record(record_path(tmp_path, c))
        if c.method == "ok":
            assert rec["status"] == "ok" and rec["error"] is None
            continue
        assert rec["status"] == "failed"
        assert rec["episodes"] == [] and rec["curve"] == [] and rec["success_rate"] == 0.0
        assert set(rec["error"]) == {"type", "message", "traceback"}
        assert rec["cell"] == c.to_dict()
        errors[c.method] = rec["error"]
    assert errors["raise"]["type"] == "RuntimeError"
    assert "fake failure" in errors["raise"]["message"]
    assert "raising_cell" in errors["raise"]["traceback"]
    assert errors["nan"]["type"] == "NonFiniteResult"
    assert "episodes[0].return" in errors["nan"]["message"]
    assert errors["sleep"]["type"] == "Timeout"
    assert "sleeping_cell" in errors["sleep"]["traceback"]  # stack dumped before the kill
    assert errors["crash"]["type"] == "WorkerCrashed" and "SIGSEGV" in errors["crash"]["message"]
    assert errors["invalid"]["type"] == "InvalidRecord"

    # the CLI's exit code is the number of failed cells; the rerun retries all five
    f = tmp_path / "s.toml"
    f.write_text('tasks=["t-v1"]\nmethods=["ok","raise","nan","invalid"]\nbackends=["pybullet"]\n'
                 'seeds=[0]\nepisodes=3\n')
    args = parse(["sweep", "run", str(f), "--out", str(tmp_path), "--workers", "2",
                  "--cell-fn", "fake_cells:by_method"])
    assert args.func(args) == 3
    err = capsys.readouterr().err
    assert "3 run, 0 ok, 3 failed" in err


def test_progress_prints_one_line_per_cell_with_an_eta(tmp_path):
    stream = io.StringIO()
    run_sweep(small_spec(methods=("ok", "raise")), tmp_path, LocalExecutor(2),
              cell_fn="fake_cells:by_method", progress=Progress(stream=stream))
    lines = [ln for ln in stream.getvalue().splitlines() if ln.startswith("[")]
    assert len(lines) == 4 and all(" eta 0:00:0" in ln for ln in lines)
    assert sum("FAILED  RuntimeError: fake failure" in ln for ln in lines) == 2
    assert lines[-1].startswith("[4/4] ") and lines[-1].endswith("eta 0:00:00")


def test_workers_pin_threads(tmp_path):
    spec = small_spec(seeds=(0,))
    run_sweep(spec, tmp_path, LocalExecutor(1), cell_fn="fake_cells:threads_cell")
    rec = load_record(record_path(tmp_path, expand(spec)[0]))
    assert rec["method"]["config"]["env"] == {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1",
                                              "OPENBLAS_NUM_THREADS": "1"}


def test_a_second_sweep_on_the_same_dir_is_refused(tmp_path):
    with sweep_lock(tmp_path):
        with pytest.raises(SweepError, match="another sweep .* is writing to"):
            run_sweep(small_spec(), tmp_path, LocalExecutor(1), cell_fn="fake_cells:ok_cell")
    run_sweep(small_spec(), tmp_path, LocalExecutor(1), cell_fn="fake_cells:ok_cell")


def test_sigkill_mid_sweep_then_resume(tmp_path):
    """SIGKILL the driver mid-way; after a restart every cell has exactly one valid record."""
    f = tmp_path / "s.toml"
    f.write_text('tasks=["t-v1"]\nmethods=["short"]\nbackends=["pybullet"]\n'
                 'seeds=[0,1,2,3,4,5,6,7]\nepisodes=3\n')
    out = tmp_path / "out"
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(HERE), os.environ.get("PYTHONPATH", "")]),
               FAKE_SLEEP_S="0.4")
    cmd = [sys.executable, "-m", "resbench.sweep", "run", str(f), "--out", str(out),
           "--workers", "2", "--cell-fn", "fake_cells:short_cell"]
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 20
    while len(list(out.rglob("seed*.json"))) < 2 and time.monotonic() < deadline:
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    n_before = len(list(out.rglob("seed*.json")))
    assert 2 <= n_before < 8, "kill the sweep while it is running"
    done = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert f"{n_before} done, {8 - n_before} to run" in done.stderr
    files = sorted(p for p in out.rglob("*") if p.is_file() and p.name != ".sweep.lock")
    assert len(files) == 8 and all(p.suffix == ".json" for p in files), files
    spec = SweepSpec.from_toml(f)
    assert [s for _, s in plan(spec, out)] == ["done"] * 8


# ----------------------------------------------------------------------------- executors


def test_ray_missing_says_how_to_install(monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # makes `import ray` raise ImportError
    with pytest.raises(ExecutorError, match=r"pip install 'resbench\[ray\]'"):
        RayExecutor()


def test_local_and_ray_give_identical_records(tmp_path):
    ray = pytest.importorskip("ray")
    spec = small_spec(methods=("ok", "raise", "nan"), seeds=(0, 1))
    run_sweep(spec, tmp_path / "local", LocalExecutor(2), cell_fn="fake_cells:by_method")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        res = run_sweep(spec, tmp_path / "ray", RayExecutor(), cell_fn="fake_cells:by_method")
    finally:
        ray.shutdown()
    assert res.n_failed == 4
    for c in expand(spec):
        a = load_record(record_path(tmp_path / "local", c))
        b = load_record(record_path(tmp_path / "ray", c))
        if a["status"] == "failed":  # tracebacks name the same frames
            a["error"].pop("traceback"), b["error"].pop("traceback")
        assert strip_times(a) == strip_times(b)
