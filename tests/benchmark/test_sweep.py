"""Sweeps: spec, planning, resume, stale records, failure isolation, SIGKILL, CLI, local vs Ray.

Sweeps over fake method names (``ok``, ``raise``, ...) are resolved with
``fake_cells.fake_resolver``; the CLI tests use the registries' real task and method names (the
CLI always resolves with them) and fake cell functions, so no engine is ever built.
"""

from __future__ import annotations

import functools
import io
import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from fake_cells import fake_resolver, make_record
from resbench.cell import Cell
from resbench.cli import build_parser, main
from resbench.provenance import code_identity
from resbench.results.records import (failed_record, iter_records, load_record, record_path,
                                      validate_record, write_json_atomic)
from resbench.sweeps.cli import spec_from_args, specs_from_args
from resbench.sweeps.executors import ExecutorError, LocalExecutor, RayExecutor, check_cell_fn
from resbench.sweeps.plan import plan, resolve_all, resolve_sweeps, sweep_resolver
from resbench.sweeps.progress import Progress
from resbench.sweeps.run import find_non_finite, run_cells, run_sweep, sweep_lock
from resbench.sweeps.spec import SweepError, SweepSpec, expand

HERE = Path(__file__).resolve().parent

SPEC_TOML = """
tasks = ["block-insertion-v1", "lever-pull-v1"]
methods = ["promp", "residual-always"]
backends = ["pybullet"]
seeds = [0, 1, 2]
train_episodes = 4

[overrides.task]
position_noise_mm = 5.0
"""

REAL_TOML = """
tasks = ["block-insertion"]
methods = ["promp"]
backends = ["pybullet"]
seeds = "0-2"
train_episodes = 1

[overrides.protocol]
eval_episodes = 4
curve_episodes = 2
"""
"""Real names, resolvable by the CLI; 4 evaluation episodes keep fake records small."""

STALE_NAME_RE = re.compile(r"^seed\d+-[0-9a-f]{12}\.json\.stale-\d{8}T\d{6}Z(-\d+)?$")


def small_spec(methods=("ok",), seeds=(0, 1), tasks=("t-v1",)) -> SweepSpec:
    return SweepSpec(tasks=tasks, methods=methods, backends=("pybullet",), seeds=seeds,
                     train_episodes=3)


def write_toml(tmp_path: Path, text: str, name: str = "sweep.toml") -> Path:
    f = tmp_path / name
    f.write_text(text)
    return f


def parse(argv: list[str]):
    return build_parser().parse_args(argv)


def strip_times(rec: dict) -> dict:
    return {k: v for k, v in rec.items() if k not in ("wall_time_s", "created")}


def run_fake(spec: SweepSpec, out: Path, cell_fn: str = "fake_cells:ok_cell", workers: int = 2,
             **kw):
    return run_sweep(spec, out, LocalExecutor(workers), cell_fn=cell_fn,
                     resolver=kw.pop("resolver", fake_resolver), **kw)


# ----------------------------------------------------------------------------- spec


def test_toml_spec_expands_to_the_product_in_order(tmp_path):
    cells = expand(SweepSpec.from_toml(write_toml(tmp_path, SPEC_TOML)))
    assert len(cells) == 2 * 2 * 1 * 3
    assert [(c.task, c.method, c.seed) for c in cells[:4]] == [
        ("block-insertion-v1", "promp", 0), ("block-insertion-v1", "promp", 1),
        ("block-insertion-v1", "promp", 2), ("block-insertion-v1", "residual-always", 0)]
    assert all(c.train_episodes == 4 and c.backend == "pybullet" for c in cells)
    assert all(c.overrides == {"task": {"position_noise_mm": 5.0}} for c in cells)
    # the key hash ignores the seed only
    assert len({c.key_hash for c in cells}) == 4
    assert len({c.key for c in cells}) == 12


@pytest.mark.parametrize("seeds, expected", [
    ('"0-4"', (0, 1, 2, 3, 4)), ('"0-2,7"', (0, 1, 2, 7)), ("[3, 1]", (3, 1)), ('["5"]', (5,))])
def test_toml_seeds_take_lists_and_ranges(tmp_path, seeds, expected):
    text = SPEC_TOML.replace("seeds = [0, 1, 2]", f"seeds = {seeds}")
    spec = SweepSpec.from_toml(write_toml(tmp_path, text))
    assert spec.seeds == expected
    assert [c.seed for c in expand(spec)][:len(expected)] == list(expected)


def test_unknown_key_names_the_valid_ones(tmp_path):
    f = write_toml(tmp_path, "engines = ['sapien']\n" + SPEC_TOML)
    with pytest.raises(SweepError, match=r"unknown sweep key\(s\) \['engines'\]; valid keys: "
                                         r"\['tasks', 'methods', 'backends'"):
        SweepSpec.from_toml(f)


def test_old_episodes_key_is_refused_naming_train_episodes(tmp_path):
    f = write_toml(tmp_path, SPEC_TOML.replace("train_episodes = 4", "episodes = 4"))
    with pytest.raises(SweepError) as e:
        SweepSpec.from_toml(f)
    msg = str(e.value)
    assert msg.startswith(f"{f}: ")  # names the file
    assert "'episodes' is gone: use train_episodes" in msg
    assert "[overrides.protocol] eval_episodes" in msg  # where evaluation episodes went
    # also when train_episodes is given too
    with pytest.raises(SweepError, match="use train_episodes"):
        SweepSpec.from_dict({"tasks": ["a-v1"], "methods": ["m"], "backends": ["pybullet"],
                             "seeds": [0], "train_episodes": 2, "episodes": 2})


def test_train_episodes_is_required(tmp_path):
    f = write_toml(tmp_path, SPEC_TOML.replace("train_episodes = 4\n", ""))
    with pytest.raises(SweepError, match=r"lacks \['train_episodes'\]"):
        SweepSpec.from_toml(f)


@pytest.mark.parametrize("change, match", [
    ({"seeds": [0, -1]}, "seed -1 is out of range"),
    ({"seeds": 3}, "expected seeds like 0 1 2 or 0-4"),
    ({"seeds": [1, 1]}, r"seed\(s\) \[1\] given more than once"),
    ({"seeds": "4-2"}, "runs backwards"),
    ({"seeds": [True]}, "is not a seed"),
    ({"tasks": "block-insertion-v1"}, "non-empty list"),
    ({"methods": ["m", "m"]}, r"methods lists \['m'\] more than once"),
    ({"train_episodes": 0}, "train_episodes must be an integer >= 1"),
    ({"train_episodes": 2.5}, "train_episodes must be an integer >= 1"),
    ({"overrides": {"env": {}}}, r"unknown overrides? section\(s\) \['env'\]"),
    ({"overrides": {"task": 3}}, "overrides.task must be a table"),
])
def test_bad_specs_say_what_is_wrong(change, match):
    d = {"tasks": ["a-v1"], "methods": ["m"], "backends": ["pybullet"], "seeds": [0],
         "train_episodes": 2, **change}
    with pytest.raises(SweepError, match=match):
        SweepSpec.from_dict(d)


def test_unreadable_sweep_files_are_named(tmp_path):
    with pytest.raises(SweepError, match="no such sweep file"):
        SweepSpec.from_toml(tmp_path / "nope.toml")
    f = write_toml(tmp_path, "tasks = [\n")
    with pytest.raises(SweepError, match=rf"{re.escape(str(f))}: not a readable TOML file"):
        SweepSpec.from_toml(f)


def test_resolve_task_maps_aliases_and_dedupes():
    spec = small_spec(tasks=("lever", "lever-v2"), seeds=(0,))
    cells = expand(spec, resolve_task=lambda t: t if t.endswith("-v2") else t + "-v2")
    assert [c.task for c in cells] == ["lever-v2"]


def test_resolve_all_sets_fixed_budgets_to_zero_and_names_a_bad_cell():
    spec = SweepSpec(tasks=("block-insertion", "block-insertion-v1"),
                     methods=("promp", "residual-always"), backends=("pybullet",), seeds=(0, 1),
                     train_episodes=5)
    rcs = resolve_all(spec, sweep_resolver)
    # the alias and the id are one task: each cell once
    assert [(rc.cell.task, rc.cell.method, rc.cell.seed, rc.cell.train_episodes)
            for rc in rcs] == [("block-insertion-v1", "promp", 0, 0),
                               ("block-insertion-v1", "promp", 1, 0),
                               ("block-insertion-v1", "residual-always", 0, 5),
                               ("block-insertion-v1", "residual-always", 1, 5)]
    bad = SweepSpec(tasks=("block-insertion",), methods=("promp", "nope"),
                    backends=("pybullet",), seeds=(0,), train_episodes=5)
    with pytest.raises(SweepError, match=r"cell block-insertion/nope/pybullet/seed0: .*"
                                         r"unknown method 'nope'"):
        resolve_all(bad, sweep_resolver)


def test_flags_replace_file_keys(tmp_path):
    f = write_toml(tmp_path, SPEC_TOML)
    args = parse(["sweep", "plan", str(f), "--seeds", "0-1,5", "--methods", "promp",
                  "--set", "method.lr=0.001", "--set", "task.name=abc"])
    spec = spec_from_args(args)
    assert spec.seeds == (0, 1, 5) and spec.methods == ("promp",)
    assert spec.tasks == ("block-insertion-v1", "lever-pull-v1")
    assert spec.train_episodes == 4
    assert spec.overrides == {"task": {"position_noise_mm": 5.0, "name": "abc"},
                              "method": {"lr": 0.001}}
    for seeds in (["0-2"], ["0", "1", "2"], ["0,1", "2"]):
        args = parse(["sweep", "run", str(f), "--seeds", *seeds, "--train-episodes", "7"])
        spec = spec_from_args(args)
        assert spec.seeds == (0, 1, 2) and spec.train_episodes == 7
    args = parse(["sweep", "plan", "--tasks", "a-v1", "--methods", "m", "--backends", "pybullet",
                  "--seeds", "0", "--train-episodes", "3"])
    assert len(expand(spec_from_args(args))) == 1
    with pytest.raises(SweepError, match="give a sweep FILE, or all of --methods, --backends, "
                                         "--seeds, --train-episodes"):
        spec_from_args(parse(["sweep", "plan", "--tasks", "a-v1"]))


def test_find_non_finite_names_the_field():
    assert find_non_finite({"a": [1.0, {"b": float("nan")}]}) == "a[1].b"
    assert find_non_finite({"a": float("inf")}) == "a"
    assert find_non_finite({"a": [1, 2.5, "nan", None]}) is None


def test_cell_fn_and_timeout_are_checked(tmp_path):
    with pytest.raises(ExecutorError, match="'module:attr'"):
        check_cell_fn("fake_cells.ok_cell")
    with pytest.raises(ExecutorError, match="cannot find module 'no_such_mod'"):
        check_cell_fn("no_such_mod:fn")
    with pytest.raises(SweepError, match="cannot find module 'no_such_mod'"):
        run_fake(small_spec(), tmp_path, cell_fn="no_such_mod:fn")
    with pytest.raises(SweepError, match="--timeout must be a positive number"):
        run_fake(small_spec(), tmp_path, timeout_s=0)
    assert not list(tmp_path.iterdir())  # refused before anything was written


def test_run_cells_runs_several_sweeps_cells_in_one_pool_and_refuses_a_cell_twice(tmp_path):
    a = resolve_all(small_spec(methods=("ok",)), fake_resolver)
    b = resolve_all(small_spec(methods=("ok2",)), fake_resolver)
    res = run_cells(a + b, tmp_path, LocalExecutor(2), cell_fn="fake_cells:ok_cell")
    assert (res.cells, res.ran, res.ok) == (4, 4, 4)
    assert all(load_record(record_path(tmp_path, rc.cell))["status"] == "ok" for rc in a + b)
    assert run_cells(b + a, tmp_path, LocalExecutor(2), cell_fn="fake_cells:ok_cell").skipped == 4
    with pytest.raises(SweepError, match=r"asked for twice"):
        run_cells(a + a[:1], tmp_path / "dup", LocalExecutor(1), cell_fn="fake_cells:ok_cell")
    assert not (tmp_path / "dup").exists()


def test_fake_records_are_valid_and_deterministic():
    for rc in (fake_resolver(Cell("t-v1", "ok", "pybullet", 3, 5)),
               sweep_resolver(Cell("block-insertion", "promp", "pybullet", 3, 5))):
        a, b = make_record(rc), make_record(rc)
        assert validate_record(a) is a and strip_times(a) == strip_times(b)
        assert [e["seed"] for e in a["episodes"]] == rc.protocol_obj.eval_seeds(3)
    assert len(make_record(fake_resolver(Cell("t-v1", "ok", "pybullet", 0, 5)))["episodes"]) == 4


# ----------------------------------------------------------------------------- plan / resume


def test_plan_reports_done_missing_stale_corrupt_failed(tmp_path):
    spec = small_spec(seeds=(0, 1, 2, 3, 4))
    rcs = resolve_all(spec, fake_resolver)
    paths = [record_path(tmp_path, rc.cell) for rc in rcs]
    write_json_atomic(paths[0], make_record(rcs[0]))
    paths[1].write_text(json.dumps(make_record(rcs[1]))[:-40])  # a partial write
    write_json_atomic(paths[2], failed_record(rcs[2], {"type": "RuntimeError",
                                                       "message": "boom"}, 1.0))
    rec = make_record(rcs[3])
    rec["code"]["source_hash"] = "0" * 16
    write_json_atomic(paths[3], rec)
    rows = plan(spec, tmp_path, fake_resolver)
    assert [r.cell for r in rows] == rcs
    assert [r.status for r in rows] == ["done", "corrupt", "failed", "stale", "missing"]
    assert rows[0].detail.startswith("success ")
    assert "unreadable or partial JSON" in rows[1].detail
    assert rows[2].detail == "RuntimeError: boom"
    assert "made by other code" in rows[3].detail
    assert rows[4].detail == "no record"

    def status_of(rec: dict) -> tuple[str, str]:
        write_json_atomic(paths[4], rec)
        return plan(spec, tmp_path, fake_resolver)[4][1:]

    # a valid record of another cell at this cell's path is corrupt
    status, detail = status_of(make_record(rcs[0]))
    assert status == "corrupt" and "holds the record of another cell" in detail
    # so is a hand-edited record (its contents no longer match its spec_hash) ...
    rec = make_record(rcs[4])
    rec["spec"]["task"]["config"]["clearance"] = 1.0
    status, detail = status_of(rec)
    assert status == "corrupt" and "the record was edited" in detail
    # ... and a record of the old schema
    status, detail = status_of(dict(make_record(rcs[4]), schema="resbench.record/1"))
    assert status == "corrupt" and "another ResBench version" in detail


def test_cli_plan_prints_each_cell_and_the_counts(tmp_path, capsys):
    f = write_toml(tmp_path, REAL_TOML.replace('seeds = "0-2"', 'seeds = "0-4"'))
    out = tmp_path / "out"
    rcs = resolve_all(SweepSpec.from_toml(f), sweep_resolver)
    assert [rc.cell.train_episodes for rc in rcs] == [0] * 5  # promp is fixed
    paths = [record_path(out, rc.cell) for rc in rcs]
    write_json_atomic(paths[0], make_record(rcs[0]))
    paths[1].parent.mkdir(parents=True, exist_ok=True)
    paths[1].write_text("{\"schema\": \"resbench.rec")
    write_json_atomic(paths[2], failed_record(rcs[2], {"type": "Timeout", "message": "slow"},
                                              1.0))
    rec = make_record(rcs[3])
    rec["code"]["versions"]["numpy"] = "0.0.1"
    write_json_atomic(paths[3], rec)
    assert main(["sweep", "plan", str(f), "--out", str(out)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert [ln.split()[0] for ln in lines[:5]] == ["done", "corrupt", "failed", "stale",
                                                   "missing"]
    assert all(rc.cell.key in ln for rc, ln in zip(rcs, lines))
    assert "numpy 0.0.1 -> " in lines[3]
    assert lines[5] == (f"1 of 5 cells have current records; 4 to run (1 missing, 1 stale, "
                        f"1 failed, 1 corrupt) in {out}")


def test_run_skips_done_and_reruns_corrupt_and_failed(tmp_path):
    spec = small_spec(seeds=(0, 1, 2))
    res = run_fake(spec, tmp_path)
    assert (res.cells, res.ran, res.ok, res.n_failed) == (3, 3, 3, 0)
    paths = [record_path(tmp_path, rc.cell) for rc in resolve_all(spec, fake_resolver)]
    created = [p.stat().st_mtime_ns for p in paths]

    res = run_fake(spec, tmp_path)
    assert (res.skipped, res.ran) == (3, 0)
    assert [p.stat().st_mtime_ns for p in paths] == created

    paths[0].write_text("{\"schema\": \"resbench.rec")  # truncated
    rec = json.loads(paths[1].read_text())
    rec.update(status="failed", episodes=[], curve=[], success_rate=0.0,
               error={"type": "Timeout", "message": "slow", "traceback": ""})
    write_json_atomic(paths[1], rec)
    partial = paths[2].parent / f".{paths[2].name}.abc123.tmp"  # a write killed half-way
    partial.write_text("{")
    stream = io.StringIO()
    res = run_fake(spec, tmp_path, progress=Progress(stream=stream, use_tqdm=False))
    assert (res.skipped, res.ran, res.rerun_corrupt, res.rerun_failed, res.rerun_stale) == \
        (1, 2, 1, 1, 0)
    assert [load_record(p)["status"] for p in paths] == ["ok"] * 3
    assert paths[2].stat().st_mtime_ns == created[2]
    assert not partial.exists()
    log = stream.getvalue()
    assert f"removed a partial write left by an interrupted sweep: {partial}" in log
    assert "corrupt record, rerunning" in log and "rerunning failed cell" in log
    assert "sweep: 3 cells, 1 done, 2 to run" in log


def test_stale_record_is_kept_beside_and_its_cell_rerun(tmp_path):
    """Same cell, another resolved spec (a task default changed): the old record is renamed
    ``<name>.stale-<stamp>``, never overwritten, never read as a record; ``reuse_stale`` keeps
    it as the cell's record."""
    spec = small_spec(seeds=(0, 1))
    old = functools.partial(fake_resolver, task_config={"clearance": 0.002})
    new = functools.partial(fake_resolver, task_config={"clearance": 0.003})
    run_fake(spec, tmp_path, resolver=old)
    rcs = resolve_all(spec, new)
    paths = [record_path(tmp_path, rc.cell) for rc in rcs]
    assert paths == [record_path(tmp_path, rc.cell) for rc in resolve_all(spec, old)]
    before = [p.read_bytes() for p in paths]

    rows = plan(spec, tmp_path, new)
    assert [r.status for r in rows] == ["stale", "stale"]
    assert "task.config.clearance: 0.002 -> 0.003" in rows[0].detail

    stream = io.StringIO()
    res = run_fake(spec, tmp_path, resolver=new, reuse_stale=True,
                   progress=Progress(stream=stream, use_tqdm=False))
    assert (res.skipped, res.ran, res.rerun_stale) == (2, 0, 0)
    assert [p.read_bytes() for p in paths] == before
    assert not list(tmp_path.rglob("*.stale-*"))
    assert "stale record reused (--reuse-stale)" in stream.getvalue()

    stream = io.StringIO()
    res = run_fake(spec, tmp_path, resolver=new, progress=Progress(stream=stream, use_tqdm=False))
    assert (res.skipped, res.ran, res.rerun_stale, res.ok) == (0, 2, 2, 2)
    for rc, p, old_bytes in zip(rcs, paths, before):
        kept = list(p.parent.glob(f"{p.name}.stale-*"))
        assert len(kept) == 1 and STALE_NAME_RE.match(kept[0].name), kept
        assert kept[0].read_bytes() == old_bytes
        assert load_record(p)["spec_hash"] == rc.spec_hash
    assert f"kept as {kept[0].name}, rerunning" in stream.getvalue()
    assert [r.status for r in plan(spec, tmp_path, new)] == ["done", "done"]
    assert [p for p, _ in iter_records(tmp_path, include_failed=True)] == sorted(paths)

    # back to the old default: the second stale record does not overwrite the first
    res = run_fake(spec, tmp_path, resolver=old)
    assert res.rerun_stale == 2
    for p in paths:
        assert len(list(p.parent.glob(f"{p.name}.stale-*"))) == 2
    assert [p for p, _ in iter_records(tmp_path, include_failed=True)] == sorted(paths)


def test_record_of_other_code_is_stale(tmp_path):
    spec = small_spec(seeds=(0, 1, 2))
    run_fake(spec, tmp_path)
    paths = [record_path(tmp_path, rc.cell) for rc in resolve_all(spec, fake_resolver)]
    edits = [("source_hash", "0" * 16), ("versions", {"python": "2.7"}),
             ("git_commit", "f" * 40)]  # where it came from only: still current
    for p, (k, v) in zip(paths, edits):
        rec = json.loads(p.read_text())
        rec["code"][k] = v
        write_json_atomic(p, rec)
    rows = plan(spec, tmp_path, fake_resolver)
    assert [r.status for r in rows] == ["stale", "stale", "done"]
    assert rows[0].detail.startswith(f"made by other code: source {'0' * 16} -> "
                                     f"{code_identity()['source_hash']}")
    assert "python 2.7 -> " in rows[1].detail

    res = run_fake(spec, tmp_path, reuse_stale=True)
    assert (res.skipped, res.ran) == (3, 0)
    res = run_fake(spec, tmp_path)
    assert (res.skipped, res.ran, res.rerun_stale) == (1, 2, 2)
    assert load_record(paths[0])["code"]["source_hash"] == code_identity()["source_hash"]
    kept = list(paths[0].parent.glob(f"{paths[0].name}.stale-*"))
    assert len(kept) == 1 and json.loads(kept[0].read_text())["code"]["source_hash"] == "0" * 16


def test_failures_are_recorded_and_the_sweep_goes_on(tmp_path):
    spec = small_spec(methods=("ok", "raise", "nan", "sleep", "crash", "invalid", "wrong-spec"),
                      seeds=(0,))
    t0 = time.monotonic()
    res = run_fake(spec, tmp_path, cell_fn="fake_cells:by_method", timeout_s=3.0)
    assert time.monotonic() - t0 < 20
    assert res.n_failed == 6 and res.ok == 1
    errors = {}
    for rc in resolve_all(spec, fake_resolver):
        rec = load_record(record_path(tmp_path, rc.cell))
        assert rec["cell"] == rc.cell.to_dict() and rec["spec_hash"] == rc.spec_hash
        if rc.cell.method == "ok":
            assert rec["status"] == "ok" and rec["error"] is None
            continue
        assert rec["status"] == "failed"
        assert rec["episodes"] == [] and rec["curve"] == [] and rec["success_rate"] == 0.0
        assert set(rec["error"]) == {"type", "message", "traceback"}
        errors[rc.cell.method] = rec["error"]
    assert sorted(c.key for c in res.failed) == sorted(
        rc.cell.key for rc in resolve_all(spec, fake_resolver) if rc.cell.method != "ok")
    assert errors["raise"]["type"] == "RuntimeError"
    assert "fake failure" in errors["raise"]["message"]
    assert "raising_cell" in errors["raise"]["traceback"]
    assert errors["nan"]["type"] == "NonFiniteResult"
    assert "episodes[0].return" in errors["nan"]["message"]
    assert errors["sleep"]["type"] == "Timeout"
    assert "sleeping_cell" in errors["sleep"]["traceback"]  # stack dumped before the kill
    assert errors["crash"]["type"] == "WorkerCrashed" and "SIGSEGV" in errors["crash"]["message"]
    assert errors["invalid"]["type"] == "InvalidRecord"
    assert "success_rate 2.0 is not in [0, 1]" in errors["invalid"]["message"]
    assert errors["wrong-spec"]["type"] == "InvalidRecord"
    assert "not of the cell it was run for" in errors["wrong-spec"]["message"]

    # the rerun retries the failed cells only
    res = run_fake(spec, tmp_path, cell_fn="fake_cells:ok_cell")
    assert (res.skipped, res.ran, res.rerun_failed, res.ok) == (1, 6, 6, 6)


def test_cli_run_exit_codes_0_and_1(tmp_path, capsys):
    f = write_toml(tmp_path, REAL_TOML)
    out = tmp_path / "out"
    run = ["sweep", "run", str(f), "--out", str(out), "--workers", "2"]
    assert main([*run, "--seeds", "0", "1", "--cell-fn", "fake_cells:ok_cell"]) == 0
    err = capsys.readouterr().err
    assert "sweep done: 2 cells, 0 already done, 2 run (0 stale), 2 ok, 0 failed" in err

    # some cells fail: exit 1, and their records are listed
    assert main([*run, "--cell-fn", "fake_cells:raising_cell"]) == 1
    err = capsys.readouterr().err
    assert "sweep done: 3 cells, 2 already done, 1 run (0 stale), 0 ok, 1 failed" in err
    failed = [ln for ln in err.splitlines() if ln.startswith("  failed: ")]
    rc2 = resolve_all(SweepSpec.from_toml(f), sweep_resolver)[2]
    assert failed == [f"  failed: {rc2.cell.key}  ({record_path(out, rc2.cell)})"]
    assert "FAILED  RuntimeError: fake failure" in err

    assert main([*run, "--cell-fn", "fake_cells:ok_cell"]) == 0
    assert "3 cells, 2 already done, 1 run (0 stale), 1 ok, 0 failed" in capsys.readouterr().err
    assert all(load_record(record_path(out, rc.cell))["status"] == "ok"
               for rc in resolve_all(SweepSpec.from_toml(f), sweep_resolver))


def test_resolve_sweeps_goes_seed_by_seed_and_keeps_a_shared_cell_once():
    a = small_spec(methods=("ok",), seeds=(0, 1))
    b = small_spec(methods=("ok2", "ok"), seeds=(0, 1, 2))    # shares a's two cells
    cells = resolve_sweeps([a, b], fake_resolver)
    assert [(rc.cell.seed, rc.cell.method) for rc in cells] == [
        (0, "ok"), (0, "ok2"), (1, "ok"), (1, "ok2"), (2, "ok2"), (2, "ok")]
    assert len({rc.cell.key for rc in cells}) == len(cells)


def test_cli_several_sweep_files_run_in_one_pool_into_one_out(tmp_path, capsys):
    f1 = write_toml(tmp_path, REAL_TOML, "a.toml")
    f2 = write_toml(tmp_path, REAL_TOML + "\n[overrides.task]\nclearance = 0.002\n",
                    "b.toml")
    out = tmp_path / "out"
    specs = specs_from_args(parse(["sweep", "run", str(f1), str(f2), "--seeds", "0-1"]))
    assert [s.seeds for s in specs] == [(0, 1), (0, 1)]          # the flag replaces both files'
    assert specs[1].overrides["task"] == {"clearance": 0.002}
    with pytest.raises(SweepError, match="expected one sweep FILE, got 2"):
        spec_from_args(parse(["sweep", "run", str(f1), str(f2)]))

    run = ["sweep", "run", str(f1), str(f2), str(f1), "--out", str(out), "--workers", "2",
           "--cell-fn", "fake_cells:ok_cell"]
    assert main(run) == 0           # f1 twice: its cells are the same records, run once
    assert "sweep done: 6 cells, 0 already done, 6 run (0 stale), 6 ok, 0 failed" in \
        capsys.readouterr().err
    cells = resolve_sweeps([SweepSpec.from_toml(f1), SweepSpec.from_toml(f2)], sweep_resolver)
    assert len(cells) == 6 and all(
        load_record(record_path(out, rc.cell))["status"] == "ok" for rc in cells)
    assert main(["sweep", "plan", str(f1), str(f2), "--out", str(out)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[-1].startswith("6 of 6 cells have current records; 0 to run")
    assert [ln.split()[1] for ln in lines[:-1]] == [rc.cell.key for rc in cells]
    assert main(run) == 0
    assert "6 cells, 6 already done, 0 run" in capsys.readouterr().err


def test_cli_run_bad_input_exits_2_with_one_line(tmp_path, capsys, monkeypatch):
    f = write_toml(tmp_path, REAL_TOML)
    old = write_toml(tmp_path, REAL_TOML.replace("train_episodes", "episodes"), "old.toml")
    out = tmp_path / "out"
    run = ["sweep", "run", "--out", str(out), "--cell-fn", "fake_cells:ok_cell"]

    def error_line(argv: list[str]) -> str:
        assert main(argv) == 2
        lines = capsys.readouterr().err.splitlines()
        assert len(lines) == 1 and lines[0].startswith("benchmark: error: "), lines
        return lines[0]

    assert "'episodes' is gone: use train_episodes" in error_line([*run, str(old)])
    assert str(old) in error_line([*run, str(old)])
    assert "unknown method 'nope'" in error_line([*run, str(f), "--methods", "nope"])
    assert "unknown sweep key(s)" in error_line(
        [*run, str(write_toml(tmp_path, "engine = 1\n" + REAL_TOML, "x.toml"))])
    assert "cannot find module 'nomod'" in error_line([*run, str(f), "--cell-fn", "nomod:fn"])
    assert "--address is for --executor ray" in error_line([*run, str(f), "--address", "auto"])
    with sweep_lock(out):
        line = error_line([*run, str(f)])
        assert f"another sweep (pid {os.getpid()}) is writing to {out}" in line
    with monkeypatch.context() as m:
        m.setitem(sys.modules, "ray", None)  # makes `import ray` raise ImportError
        assert "pip install 'resbench[ray]'" in error_line([*run, str(f), "--executor", "ray"])
    assert not list(out.rglob("*.json"))  # nothing ran
    with pytest.raises(SystemExit) as e:  # argparse's own errors are exit 2 too
        main([*run, str(f), "--timeout", "0"])
    assert e.value.code == 2


def test_progress_prints_one_line_per_cell_with_an_eta(tmp_path):
    stream = io.StringIO()
    run_fake(small_spec(methods=("ok", "raise")), tmp_path, cell_fn="fake_cells:by_method",
             progress=Progress(stream=stream))
    lines = [ln for ln in stream.getvalue().splitlines() if ln.startswith("[")]
    assert len(lines) == 4 and all(" eta 0:00:0" in ln for ln in lines)
    assert sum("FAILED  RuntimeError: fake failure" in ln for ln in lines) == 2
    assert sum("ok      success " in ln for ln in lines) == 2
    assert lines[-1].startswith("[4/4] ") and lines[-1].endswith("eta 0:00:00")


def test_workers_pin_threads(tmp_path):
    spec = small_spec(seeds=(0,))
    run_fake(spec, tmp_path, cell_fn="fake_cells:threads_cell", workers=1)
    rec = load_record(record_path(tmp_path, resolve_all(spec, fake_resolver)[0].cell))
    assert rec["extra"]["env"] == {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1",
                                   "OPENBLAS_NUM_THREADS": "1"}


def test_a_second_sweep_on_the_same_dir_is_refused(tmp_path):
    with sweep_lock(tmp_path):
        with pytest.raises(SweepError, match="another sweep .* is writing to"):
            run_fake(small_spec(), tmp_path, workers=1)
    assert run_fake(small_spec(), tmp_path, workers=1).ok == 2


def test_sigkill_mid_sweep_then_resume(tmp_path):
    """SIGKILL the driver mid-way; after a restart every cell has exactly one valid record."""
    f = write_toml(tmp_path, REAL_TOML.replace('seeds = "0-2"', 'seeds = "0-7"'))
    out = tmp_path / "out"
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        filter(None, [str(HERE), os.environ.get("PYTHONPATH")])), FAKE_SLEEP_S="0.4")
    cmd = [sys.executable, "-m", "resbench", "sweep", "run", str(f), "--out", str(out),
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
    assert [r.status for r in plan(SweepSpec.from_toml(f), out, sweep_resolver)] == ["done"] * 8


# ----------------------------------------------------------------------------- executors


def test_ray_missing_says_how_to_install(monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # makes `import ray` raise ImportError
    with pytest.raises(ExecutorError, match=r"pip install 'resbench\[ray\]'"):
        RayExecutor()


def test_local_and_ray_give_identical_records(tmp_path):
    ray = pytest.importorskip("ray")
    spec = small_spec(methods=("ok", "raise", "nan"), seeds=(0, 1))
    run_fake(spec, tmp_path / "local", cell_fn="fake_cells:by_method")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        res = run_sweep(spec, tmp_path / "ray", RayExecutor(), cell_fn="fake_cells:by_method",
                        resolver=fake_resolver)
    finally:
        ray.shutdown()
    assert res.n_failed == 4
    for rc in resolve_all(spec, fake_resolver):
        a = load_record(record_path(tmp_path / "local", rc.cell))
        b = load_record(record_path(tmp_path / "ray", rc.cell))
        if a["status"] == "failed":  # tracebacks name the same frames
            a["error"].pop("traceback"), b["error"].pop("traceback")
        assert strip_times(a) == strip_times(b)


@pytest.mark.parametrize("path", sorted((Path(__file__).parents[2] / "experiments" / "sweeps")
                                        .glob("*.toml")), ids=lambda p: p.name)
def test_every_sweep_file_of_the_repo_resolves(path):
    """The sweep files under ``experiments/sweeps/`` parse and every cell resolves against the
    real task and method registries (an override a config does not have is an error there)."""
    from resbench.tasks.registry import resolve
    cells = resolve_all(SweepSpec.from_toml(path), resolve_task=lambda t: resolve(t).id)
    assert cells
