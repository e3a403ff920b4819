"""Tests for ``benchmark info``: field docs read from the source, descriptions, errors, imports."""

from __future__ import annotations

import argparse
import subprocess
import sys
from dataclasses import dataclass, field

import pytest

from resbench.baselines.methods import UnknownMethodError
from resbench.info import (
    FieldInfo, add_info_parser, describe, describe_method, describe_task, field_docs,
    method_field_docs, task_field_docs)
from resbench.tasks.registry import UnknownTaskError


@dataclass(frozen=True)
class _Inner:
    """A nested config."""

    x: int = 1
    """The x, e.g. ``3``. Second sentence."""


@dataclass(frozen=True)
class _Outer:
    """A config with a nested one."""

    span: tuple[float, float] = (0.5, 1.0)
    """A range (m; see ``f(x). Really``) over
    two lines. Not this."""
    inner: _Inner = field(default_factory=_Inner)
    """Nested."""
    bare: str = "a"


def _by_name(fields: list[FieldInfo]) -> dict[str, FieldInfo]:
    return {f.name: f for f in fields}


def test_field_docs_of_a_small_config_written_out():
    # Tuples become lists, nested fields are dotted (not listed themselves), overrides apply to
    # nested fields, the doc is the first sentence (not cut inside brackets or after "e.g.").
    assert field_docs(_Outer, {"inner": {"x": 2}}) == [
        FieldInfo("span", "tuple[float, float]", [0.5, 1.0],
                  "A range (m; see ``f(x). Really``) over two lines."),
        FieldInfo("inner.x", "int", 2, "The x, e.g. ``3``."),
        FieldInfo("bare", "str", "a", ""),
    ]


def test_block_insertion_fields():
    fields = _by_name(task_field_docs("block-insertion"))
    assert fields["clearance"] == FieldInfo(
        "clearance", "float", 0.002, "Total clearance of the hole: hole side − block side (m).")
    assert fields["episode_seconds"] == FieldInfo(
        "episode_seconds", "float", 12.0, "Robot time of one episode (s).")
    assert fields["peg_half_size"].default == [0.015, 0.015, 0.04]
    assert fields["peg_half_size"].type == "tuple[float, float, float]"
    assert fields["gains.translational_stiffness"] == FieldInfo(
        "gains.translational_stiffness", "float", 300.0, "k_p, N/m, the same along x, y, z.")
    assert "gains" not in fields and "joint_friction.coulomb" in fields


def test_task_overrides_change_the_default():
    from resbench.tasks.block_insertion import BlockInsertionConfig
    fields = _by_name(field_docs(BlockInsertionConfig, {"clearance": 0.003}))
    assert fields["clearance"].default == 0.003


def test_method_fields_apply_the_spec_config():
    variance = _by_name(method_field_docs("residual-variance-gate"))
    always = _by_name(method_field_docs("residual-always"))
    assert variance["gate"].default == "variance" and always["gate"].default == "always"
    assert variance["gate"].type == "Literal['none', 'always', 'distance', 'variance']"
    assert variance["learning_rate"] == FieldInfo(
        "learning_rate", "float", 3e-4,
        "Adam learning rate of actor, critics and entropy coefficient.")
    assert variance["demos.n"] == FieldInfo("demos.n", "int", 20, "Number of demonstrations.")


def test_describe_task_sections_spaces_and_fields():
    text = describe_task("block-insertion")
    lines = text.splitlines()
    assert lines[0].split() == ["task", "block-insertion-v1"]
    assert "aliases  block-insertion" in lines
    for title in ("Task description", "Randomizations", "Observations", "Actions", "Reward",
                  "Success conditions"):
        assert title in lines, f"section {title!r} missing"
    obs = next(line for line in lines if line.lstrip().startswith("observation"))
    act = next(line for line in lines if line.lstrip().startswith("action "))
    assert "shape (14,)  float32  low [-inf ×13, 0]  high [inf ×13, 1]" in obs
    assert "shape (7,)  float32  low [-1 ×2, -0.5, -1 ×4]  high [1 ×7]" in act
    row = next(line for line in lines if line.lstrip().startswith("clearance "))
    assert row.split()[:3] == ["clearance", "float", "0.002"]
    assert any(line.lstrip().startswith("gains.damping_ratio ") for line in lines)


def test_describe_method():
    import resbench.baselines.priors.nominal as nominal
    text = describe_method("residual-variance-gate")
    assert "kind     learns" in text and '"variance"' in text
    promp = describe_method("promp")
    assert "kind     fixed" in promp
    assert nominal.__doc__.splitlines()[0] in promp  # the module docstring's first paragraph
    assert any(line.split()[:3] == ["demos.n", "int", "20"] for line in promp.splitlines())


def test_unknown_names_suggest_close_ones():
    with pytest.raises(UnknownTaskError, match="Did you mean 'block-insertion'"):
        describe_task("block-insertoin")
    with pytest.raises(UnknownMethodError, match="Did you mean 'residual-variance-gate'"):
        describe_method("residual-varience-gate")
    with pytest.raises(UnknownTaskError, match="neither a task nor a method.*'residual-always'"):
        describe("residual-alway")
    with pytest.raises(UnknownTaskError, match="neither a task nor a method.*'block-insertion'"):
        describe("block-insert")


def test_info_subcommand(capsys):
    parser = argparse.ArgumentParser(prog="benchmark")
    add_info_parser(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(["info", "promp"])
    assert args.func(args) == 0
    assert capsys.readouterr().out.splitlines()[0].split() == ["method", "promp"]


def test_no_physics_engine_is_imported():
    code = ("import sys\n"
            "from resbench.info import describe_method, describe_task\n"
            "describe_task('block-insertion'); describe_method('residual-variance-gate')\n"
            "loaded = [m for m in ('pybullet', 'sapien') if m in sys.modules]\n"
            "assert not loaded, loaded\n")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                            timeout=60)
    assert result.returncode == 0, result.stderr
