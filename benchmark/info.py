"""``benchmark info NAME``: what a task or a method is, read from its registry spec and its code.

Everything is taken from the code, so it cannot drift from it: the spec's fields, the class's
docstring (a task's ``**Section**`` paragraphs, a method's leading paragraphs), the spaces of a
task instance (built without an engine: ``make_task`` constructs the task, only ``TaskEnv``
builds a world) and the config dataclass — each field's docstring is read with ``ast`` from the
class source, recursing into nested dataclasses with dotted names (``gains.damping_ratio``, the
names ``--set task.gains.damping_ratio=...`` takes). Defaults are the *effective* ones: the
class's defaults with the registry spec's ``config`` overrides applied.

Importing a task class imports pinocchio (the controller's model); importing a residual method's
class imports torch and stable-baselines3 (its config lives in ``resbench.baselines.sac.config``).
No physics engine is imported.
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import difflib
import inspect
import json
import re
import sys
import textwrap
import typing
from typing import Any

from resbench.baselines.methods import UnknownMethodError, methods, resolve_method
from resbench.core.config import apply_overrides, to_dict
from resbench.core.entry_points import load_entry_point
from resbench.tasks.registry import UnknownTaskError, aliases, registry, resolve

_SECTION_RE = re.compile(r"^\*\*(?P<title>[^*\n]+?)[.:]?\*\*[.:]?", re.MULTILINE)
_HEADING_RE = re.compile(r"^.+\n[-=~]{3,}\s*$", re.MULTILINE)
_ABBREVIATIONS = ("e.g.", "i.e.", "et al.", "cf.", "vs.", "approx.")


@dataclasses.dataclass(frozen=True)
class FieldInfo:
    """One (possibly nested) config field as a user sets it."""

    name: str
    """Dotted name, e.g. ``gains.damping_ratio`` (``--set task.gains.damping_ratio=...``)."""
    type: str
    """The annotation as written in the source, e.g. ``tuple[float, float]``."""
    default: Any
    """Effective default, JSON-like (tuples as lists)."""
    doc: str
    """First sentence of the field's docstring ("" when it has none)."""


def _first_sentence(doc: str) -> str:
    """The first sentence of the first paragraph of ``doc``, on one line (a full stop followed by
    a space, outside brackets and not ending an abbreviation such as ``e.g.``, ends it)."""
    para = " ".join(inspect.cleandoc(doc).split("\n\n")[0].split())
    depth = 0
    for i, ch in enumerate(para):
        depth += (ch in "([{") - (ch in ")]}")
        if ch == "." and depth == 0 and para[i + 1:i + 2] == " " \
                and not para[:i + 1].lower().endswith(_ABBREVIATIONS):
            return para[:i + 1]
    return para


def _source_docs(cls: type) -> dict[str, tuple[str, str]]:
    """``{field: (annotation source, docstring)}`` from the bodies of ``cls`` and its bases."""
    out: dict[str, tuple[str, str]] = {}
    for klass in reversed(cls.__mro__):
        if not dataclasses.is_dataclass(klass):
            continue
        node = ast.parse(textwrap.dedent(inspect.getsource(klass))).body[0]
        body = node.body if isinstance(node, ast.ClassDef) else []
        for stmt, nxt in zip(body, body[1:] + [None]):
            if isinstance(stmt, ast.AnnAssign) and isinstance(stmt.target, ast.Name):
                doc = ""
                if isinstance(nxt, ast.Expr) and isinstance(nxt.value, ast.Constant) \
                        and isinstance(nxt.value.value, str):
                    doc = nxt.value.value
                out[stmt.target.id] = (ast.unparse(stmt.annotation), doc)
    return out


def field_docs(cls: type, overrides: dict | None = None, prefix: str = "") -> list[FieldInfo]:
    """Every field of dataclass ``cls`` (nested dataclasses recursively, dotted names), with the
    defaults of ``cls()`` after ``overrides`` (a registry spec's ``config``) are applied."""
    if not dataclasses.is_dataclass(cls):
        raise TypeError(f"field_docs needs a dataclass, got {cls!r}; pass a config_class")
    return _fields(apply_overrides(cls(), overrides, f"{cls.__name__} overrides"), prefix)


def _fields(cfg: Any, prefix: str) -> list[FieldInfo]:
    cls = type(cfg)
    docs, hints = _source_docs(cls), typing.get_type_hints(cls)
    out: list[FieldInfo] = []
    for f in dataclasses.fields(cls):
        value = getattr(cfg, f.name)
        if dataclasses.is_dataclass(hints[f.name]) and dataclasses.is_dataclass(value):
            out += _fields(value, f"{prefix}{f.name}.")
            continue
        annotation, doc = docs.get(f.name, (str(hints[f.name]), ""))
        out.append(FieldInfo(prefix + f.name, annotation, to_dict(value) if
                             isinstance(value, (list, tuple)) else value, _first_sentence(doc)))
    return out


def task_field_docs(name: str) -> list[FieldInfo]:
    """The config fields of task ``name`` (id or alias) with the spec's overrides applied."""
    spec = resolve(name)
    return field_docs(spec.load_class().config_class, spec.config)


def method_field_docs(name: str) -> list[FieldInfo]:
    """The config fields of method ``name`` with the spec's overrides applied."""
    spec = resolve_method(name)
    return field_docs(load_entry_point(spec.entry_point).config_class, spec.config)


# -- formatting ----------------------------------------------------------------------------------
def _value(v: Any) -> str:
    try:
        return json.dumps(v, ensure_ascii=False)
    except (TypeError, ValueError):
        return repr(v)


def _table(rows: list[list[str]], indent: str = "  ") -> list[str]:
    """Rows as left-aligned columns (the last column is not padded)."""
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]) - 1)]
    return [indent + "  ".join([c.ljust(w) for c, w in zip(r, widths)] + [r[-1]]).rstrip()
            for r in rows]


def _fields_table(fields: list[FieldInfo], scope: str) -> list[str]:
    head = f"Config ({len(fields)} fields; set with --set {scope}.NAME=VALUE)"
    rows = [["name", "type", "default", "doc"]]
    rows += [[f.name, f.type, _value(f.default), f.doc] for f in fields]
    return [head, *_table(rows)]


def _runs(values: Any) -> str:
    """``[-inf, -inf, 0]`` -> ``-inf ×2, 0`` (run-length, ``%g`` numbers)."""
    parts: list[list] = []
    for x in (float(v) for v in values):
        if parts and parts[-1][0] == x:
            parts[-1][1] += 1
        else:
            parts.append([x, 1])
    return ", ".join(f"{x:g}" + (f" ×{n}" if n > 1 else "") for x, n in parts)


def _space(space: Any) -> str:
    low, high = getattr(space, "low", None), getattr(space, "high", None)
    if low is None or high is None:
        return repr(space)
    return f"shape {tuple(space.shape)}  {space.dtype}  low [{_runs(low.ravel())}]  " \
           f"high [{_runs(high.ravel())}]"


def _sections(doc: str) -> list[tuple[str, str]]:
    """``(title, text)`` for each ``**Title.**`` paragraph group of a task docstring."""
    doc = inspect.cleandoc(doc or "")
    marks = list(_SECTION_RE.finditer(doc))
    ends = [m.start() for m in marks[1:]] + [len(doc)]
    return [(m["title"].strip(), doc[m.end():end].lstrip(" :.\n").rstrip())
            for m, end in zip(marks, ends)]


def _lead_paragraphs(doc: str | None, limit: int = 3) -> list[str]:
    """Up to ``limit`` paragraphs of ``doc`` before its first section heading."""
    doc = inspect.cleandoc(doc or "")
    heading = _HEADING_RE.search(doc)
    head = doc[:heading.start()] if heading else doc
    return [p.strip() for p in head.split("\n\n") if p.strip()][:limit]


def _block(title: str, text: str) -> list[str]:
    return [title, *("  " + line if line else "" for line in text.splitlines())]


# -- descriptions --------------------------------------------------------------------------------
def describe_task(name: str) -> str:
    """A plain-text description of task ``name`` (id or alias); ``UnknownTaskError`` if none."""
    from resbench.tasks.env import make_task  # imports gymnasium; no engine

    spec = resolve(name)
    cls = spec.load_class()
    _, task = make_task(spec.id)
    names = [a for a, i in aliases().items() if i == spec.id]
    lines = _table([["task", spec.id], ["version", str(spec.version)],
                    ["aliases", ", ".join(names) or "-"], ["engines", ", ".join(spec.engines)],
                    ["steps", f"{spec.max_episode_steps} policy steps per episode"],
                    ["summary", spec.summary]], indent="")
    doc = cls.__doc__ or sys.modules[cls.__module__].__doc__
    for title, text in _sections(doc):
        lines += ["", *_block(title, text)]
    lines += ["", "Spaces", *_table([["observation", _space(task.observation_space)],
                                     ["", spec.observation_summary],
                                     ["action", _space(task.action_space)],
                                     ["", spec.action_summary]])]
    lines += ["", *_fields_table(field_docs(cls.config_class, spec.config), "task")]
    return "\n".join(lines) + "\n"


def describe_method(name: str) -> str:
    """A plain-text description of method ``name``; ``UnknownMethodError`` if none."""
    spec = resolve_method(name)
    cls = load_entry_point(spec.entry_point)
    lines = _table([["method", spec.name], ["kind", "learns" if spec.learns else "fixed"],
                    ["class", spec.entry_point], ["summary", spec.summary],
                    ["config", _value(spec.config) if spec.config else "class defaults"]],
                   indent="")
    paragraphs = _lead_paragraphs(cls.__dict__.get("__doc__"))
    paragraphs += _lead_paragraphs(sys.modules[cls.__module__].__doc__)
    lines += ["", *_block("Description", "\n\n".join(paragraphs))]
    lines += ["", *_fields_table(field_docs(cls.config_class, spec.config), "method")]
    return "\n".join(lines) + "\n"


def describe(name: str) -> str:
    """Describe a task (id or alias) or else a method; ``UnknownTaskError`` naming close tasks
    and methods when ``name`` is neither."""
    try:
        return describe_task(name)
    except UnknownTaskError:
        pass
    try:
        return describe_method(name)
    except UnknownMethodError:
        pass
    tasks = sorted(set(registry) | set(aliases()))
    close = difflib.get_close_matches(name, tasks + sorted(methods), n=3, cutoff=0.5)
    hint = f" Did you mean {', '.join(repr(c) for c in close)}?" if close else ""
    raise UnknownTaskError(
        f"{name!r} is neither a task nor a method.{hint} Tasks: {', '.join(tasks)}; methods: "
        f"{', '.join(sorted(methods))} (`benchmark list` shows them).")


def cmd_info(args: argparse.Namespace) -> int:
    """``benchmark info NAME``: print the description; errors propagate to the CLI."""
    print(describe(args.name), end="")
    return 0


def add_info_parser(subparsers: Any) -> None:
    """Add the ``info`` subcommand to ``subparsers`` (from ``ArgumentParser.add_subparsers``)."""
    p = subparsers.add_parser(
        "info", help="describe a task or a method: docs, spaces, config fields and defaults",
        description="Describe a task (id or alias, e.g. block-insertion) or a method (e.g. "
                    "residual-variance-gate): its docstring, spaces and every config field "
                    "with type, effective default and doc.")
    p.add_argument("name", metavar="NAME", help="task id or alias, or method name")
    p.set_defaults(func=cmd_info)
