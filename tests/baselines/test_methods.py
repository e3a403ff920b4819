"""The method registry: every entry point loads a method class, the ones that old records store
included (``MOVED_ENTRY_POINTS``), and listing the methods imports no torch."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from resbench.baselines.base import Method
from resbench.baselines.methods import (
    MOVED_ENTRY_POINTS, POLICY_LOADERS, current_entry_point, load_method_class, methods)
from resbench.core.entry_points import load_entry_point

RESULTS = Path(__file__).resolve().parents[2] / "results"


def stored_entry_points() -> set[str]:
    """The method entry points in the records under ``results/`` (``spec.method.entry_point``;
    ``policy:...`` names a ``benchmark eval`` of a saved policy, not a class)."""
    found = set()
    for path in RESULTS.rglob("*.json"):
        try:
            rec = json.loads(path.read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError):
            continue
        method = rec.get("spec", {}).get("method") if isinstance(rec, dict) and \
            isinstance(rec.get("spec"), dict) else None
        if isinstance(method, dict) and not method["entry_point"].startswith("policy:"):
            found.add(method["entry_point"])
    return found


def test_the_records_store_entry_points_from_before_the_move():
    """Guards the test below: the committed records do name the old modules."""
    stored = stored_entry_points()
    assert stored & set(MOVED_ENTRY_POINTS), stored


@pytest.mark.parametrize("entry_point", sorted(stored_entry_points()))
def test_every_stored_entry_point_loads_a_method_class(entry_point):
    cls = load_method_class(entry_point)
    assert isinstance(cls, type) and issubclass(cls, Method), cls
    assert cls is load_entry_point(current_entry_point(entry_point))


def test_moved_entry_points_name_the_registered_classes():
    registered = {spec.entry_point for spec in methods.values()}
    for old, new in MOVED_ENTRY_POINTS.items():
        assert new in registered and old not in registered, (old, new)
        assert load_method_class(old) is load_entry_point(new)
        with pytest.raises(ImportError):            # the old module is gone, or holds no class
            load_entry_point(old)


def test_every_method_and_policy_loader_resolves():
    for spec in methods.values():
        assert issubclass(load_method_class(spec.entry_point), Method)
        spec.build_config()
    for name, entry_point in POLICY_LOADERS.items():
        assert callable(load_entry_point(entry_point)), name
    saved_by = {load_method_class(s.entry_point).policy_class for s in methods.values()}
    assert set(POLICY_LOADERS) <= saved_by, saved_by     # each loader reads some method's files


def test_the_registry_imports_no_torch():
    code = ("import sys, resbench.baselines.methods\n"
            "bad = [m for m in ('torch', 'stable_baselines3', 'rsl_rl', 'pybullet', 'sapien') "
            "if m in sys.modules]\n"
            "assert not bad, bad\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
