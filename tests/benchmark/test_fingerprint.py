"""Records that survive a refactor: the fingerprint replay, tested both ways on real cells.

A copy of the package is refactored for real (a method's module and a task utility moved,
every import rewritten) or has one constant changed (in a task, in a learner); ``benchmark
records check`` then runs on the copy, in a subprocess, over a record sealed by this code.
"""

from __future__ import annotations

import importlib.util
import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from resbench.baselines.methods import resolve_method
from resbench.cell import Cell, resolve_cell
from resbench.provenance import code_identity
from resbench.results import fingerprint as fp
from resbench.results.check import check_records
from resbench.results.records import load_record, record_path, record_status, write_json_atomic
from resbench.runner import run_cell

PACKAGES = ("resbench", "resbench.tasks", "resbench.baselines", "resbench.leaderboard",
            "resbench.core")
SMALL = {"protocol": {"eval_episodes": 2, "curve_episodes": 2}, "method": {"demos": {"n": 6}}}
"""Small cells: two evaluation episodes, a ProMP of six demonstrations."""
SMALL_SAC = {**SMALL, "method": {"demos": {"n": 6}, "learning_starts": 40, "batch_size": 32,
                                 "net_arch": [32, 32]}}
"""Residual SAC small enough to replay in seconds: two episodes of updates after a 40-step
warm-up, small networks."""


def copy_package(dest: Path) -> Path:
    """The installed package's source, laid out as its import names under ``dest``."""
    for name in PACKAGES:
        spec = importlib.util.find_spec(name)
        if spec is None or not spec.submodule_search_locations:
            continue
        target = dest.joinpath(*name.split("."))
        shutil.copytree(list(spec.submodule_search_locations)[0], target,
                        ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    return dest


def module_file(root: Path, module: str) -> Path:
    return root.joinpath(*module.split(".")).with_suffix(".py")


def rewrite_everywhere(root: Path, old: str, new: str) -> int:
    """Replace ``old`` by ``new`` (a dotted module name, as a whole word) in every source file."""
    pat = re.compile(rf"(?<![\w.]){re.escape(old)}(?![\w])")
    n = 0
    for p in root.rglob("*.py"):
        text = p.read_text()
        out = pat.sub(new, text)
        if out != text:
            p.write_text(out)
            n += 1
    return n


def move_module(root: Path, old: str, new: str) -> None:
    """A real refactor step: move module ``old`` to ``new`` and rewrite every import of it."""
    src, dst = module_file(root, old), module_file(root, new)
    assert src.exists(), src
    src.rename(dst)
    assert rewrite_everywhere(root, old, new) >= 1


def change_constant(root: Path, pattern: str, replacement: str) -> Path:
    """Change one constant: the single source line matching ``pattern`` (a regex)."""
    hits = [p for p in root.rglob("*.py") if re.search(pattern, p.read_text(), re.M)]
    assert len(hits) == 1, (pattern, hits)
    text = hits[0].read_text()
    hits[0].write_text(re.sub(pattern, replacement, text, count=1, flags=re.M))
    return hits[0]


def check_with(tree: Path, records: Path) -> tuple[int, str]:
    """``benchmark records check records`` on the package copy ``tree`` (a subprocess)."""
    env = {**os.environ, "PYTHONPATH": str(tree)}
    out = subprocess.run([sys.executable, "-m", "resbench", "records", "check", str(records),
                          "-v"], env=env, capture_output=True, text=True, timeout=600)
    return out.returncode, out.stdout + out.stderr


def sealed_record(tmp_path: Path, cell: Cell) -> Path:
    """Run ``cell`` here, write its record without a fingerprint, then seal it with ``records
    check`` (which computes the fingerprint on this code)."""
    rc = resolve_cell(cell)
    rec = run_cell(rc)
    path = write_json_atomic(record_path(tmp_path / "runs", rc.cell), rec)
    [v] = check_records(tmp_path / "runs")
    assert v.verdict == "sealed", v
    assert load_record(path)["fingerprint"]["digest"]
    return path


def test_the_copy_is_what_runs(tmp_path):
    """The subprocess imports the copy, not the installed package (else nothing is tested)."""
    tree = copy_package(tmp_path / "src")
    env = {**os.environ, "PYTHONPATH": str(tree)}
    out = subprocess.run([sys.executable, "-c", "import resbench.runner as r; print(r.__file__)"],
                         env=env, capture_output=True, text=True, check=True)
    assert out.stdout.strip().startswith(str(tree))


@pytest.mark.parametrize("method,budget,overrides,refactor,constant", [
    # a fixed method: a task constant (the goal orientation the metrics are measured against);
    # the refactor is checked on the learner below, whose replay covers the same task code
    ("promp", 0, SMALL, False, (r"^Q_GOAL = np\.array\(\[1\.0, 0\.0, 0\.0, 0\.0\]\)",
                  "Q_GOAL = np.array([0.99999988, 0.0005, 0.0, 0.0])")),
    # a learner: one constant of residual SAC's observation features (the tracking-error unit)
    ("residual-variance-gate", 1, SMALL_SAC, True,
     (r"^POS_UNIT, VEL_UNIT, ERR_UNIT, ROT_ERR_UNIT = 0\.1, 0\.1, 0\.01, 0\.1",
      "POS_UNIT, VEL_UNIT, ERR_UNIT, ROT_ERR_UNIT = 0.1, 0.1, 0.011, 0.1")),
])
def test_a_refactor_keeps_records_current_and_a_changed_constant_stales_them(
        tmp_path, method, budget, overrides, refactor, constant):
    cell = Cell("block-insertion-v1", method, "pybullet", seed=3, train_episodes=budget,
                overrides=overrides)
    path = sealed_record(tmp_path, cell)
    sealed = path.read_text()
    if refactor:
        check_a_refactor(tmp_path, method, path)

    # one constant changed: the replay differs, the record stays stale and is not rewritten
    path.write_text(sealed)
    changed = copy_package(tmp_path / "changed")
    change_constant(changed, *constant)
    rc, out = check_with(changed, tmp_path / "runs")
    assert rc == 1, out
    assert "stale" in out and "fingerprint differs" in out, out
    assert path.read_text() == sealed


def check_a_refactor(tmp_path: Path, method: str, path: Path) -> None:
    """The refactor: the method's own module and a task utility move; no number changes, so
    the sealed record at ``path`` is checked equivalent, and current after that."""
    refactored = copy_package(tmp_path / "refactored")
    module = resolve_method(method).entry_point.partition(":")[0]
    move_module(refactored, module, module + "_moved")
    move_module(refactored, "resbench.tasks.geometry", "resbench.core.geometry")
    rc, out = check_with(refactored, tmp_path / "runs")
    assert rc == 0, out
    assert "checked" in out and "replayed the same" in out, out
    rec = load_record(path)
    [entry] = rec["equivalent_code"]
    assert entry["source_hash"] != rec["code"]["source_hash"]
    assert entry["digest"] == rec["fingerprint"]["digest"]
    # checked once, it is current under that code without another replay
    rc, out = check_with(refactored, tmp_path / "runs")
    assert rc == 0 and "current" in out and "checked equivalent" in out, out


def test_status_follows_the_equivalent_code(tmp_path):
    """``record_status`` reads a record checked equivalent to today's code as done, and one
    made by other code (not checked) as stale, saying that a check could help."""
    rc = resolve_cell(Cell("block-insertion-v1", "promp", "pybullet", seed=0, overrides=SMALL))
    out = tmp_path / "runs"
    rec = fp.run_sealed(rc)
    assert rec["fingerprint"]["train_episodes"] == 0
    other = {**rec["code"], "source_hash": "0" * 16}
    write_json_atomic(record_path(out, rc.cell), {**rec, "code": other})
    status, detail = record_status(out, rc)
    assert status == "stale" and "records check" in detail
    write_json_atomic(record_path(out, rc.cell), {
        **rec, "code": other, "equivalent_code": [fp.equivalent_entry(rec["fingerprint"], "x")]})
    assert record_status(out, rc)[0] == "done"
    assert code_identity()["source_hash"] != "0" * 16


def test_a_record_without_fingerprint_from_other_code_is_unchecked(tmp_path):
    rc = resolve_cell(Cell("block-insertion-v1", "promp", "pybullet", seed=0, overrides=SMALL))
    rec = run_cell(rc)
    path = write_json_atomic(record_path(tmp_path, rc.cell),
                             {**rec, "code": {**rec["code"], "source_hash": "0" * 16}})
    before = path.read_text()
    [v] = check_records(tmp_path)
    assert v.verdict == "unchecked" and "rerun" in v.detail
    assert path.read_text() == before


def test_moved_code_locations_keep_the_spec_identity():
    rc = resolve_cell(Cell("block-insertion-v1", "promp", "pybullet", seed=0))
    spec = json.loads(json.dumps(rc.spec))
    spec["method"]["entry_point"] = "resbench.baselines.somewhere_else:PrompMethod"
    spec["task"]["spec"]["entry_point"] = "resbench.tasks.elsewhere:BlockInsertionTask"
    from resbench.cell import spec_identity
    from resbench.results.hashing import short_hash
    assert spec_identity(spec) == rc.spec_id
    assert short_hash(spec) != rc.spec_hash
    spec["method"]["config"] = {**spec["method"]["config"], "n_basis": 99}
    assert spec_identity(spec) != rc.spec_id


def test_tensors_digest_reads_the_weights(tmp_path):
    import numpy as np
    from safetensors.numpy import save_file
    save_file({"w": np.arange(4, dtype=np.float32)}, str(tmp_path / "a.safetensors"))
    d1 = fp.tensors_digest(tmp_path)
    save_file({"w": np.arange(4, dtype=np.float32) + 1e-7}, str(tmp_path / "a.safetensors"))
    assert fp.tensors_digest(tmp_path) != d1
    save_file({"w": np.arange(4, dtype=np.float32)}, str(tmp_path / "a.safetensors"),
              metadata={"note": "free text"})
    assert fp.tensors_digest(tmp_path) == d1
    assert fp.tensors_digest(tmp_path / "none") is None


def test_a_fingerprint_that_fails_costs_the_run_nothing(monkeypatch):
    def broken(request):
        raise fp.FingerprintError("the replay broke")
    monkeypatch.setattr(fp, "compute", broken)
    rc = resolve_cell(Cell("block-insertion-v1", "promp", "pybullet", seed=0, overrides=SMALL))
    rec = fp.run_sealed(rc)
    assert rec["status"] == "ok" and "fingerprint" not in rec
    assert rec["extra"]["fingerprint_error"] == "the replay broke"
