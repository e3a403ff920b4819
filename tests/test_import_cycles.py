"""Imports between resbench modules point one way: no module imports, at its top level, a module
that imports it back (directly or around a longer circle).

The graph is read from the source with ``ast``, not by importing anything: for every module
under the folders ``setup.cfg``'s ``package_dir`` maps into ``resbench``, each ``import`` and
``from ... import`` that runs when the module is imported — at module level, in a class body, in
an ``if`` / ``try`` / ``with`` block, and in ``if TYPE_CHECKING:`` (a circle in the types is still
two modules a reader must hold at once) — and names a resbench module. Imports inside functions
are left out: they are how the suite keeps torch, the engines and matplotlib lazy, and run only
when called.
"""

from __future__ import annotations

import ast
import configparser
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def package_roots(repo: Path = REPO) -> dict[str, Path]:
    """Import name → folder, from ``setup.cfg``'s ``package_dir``."""
    cfg = configparser.ConfigParser()
    cfg.read(repo / "setup.cfg")
    roots = {}
    for line in cfg["options"]["package_dir"].strip().splitlines():
        name, _, folder = (part.strip() for part in line.partition("="))
        roots[name] = repo / folder
    return roots


def module_files(roots: dict[str, Path]) -> dict[str, Path]:
    """Module name → file for every ``.py`` file under the roots (a folder mapped to its own
    import name, like ``tasks/`` under ``benchmark/``'s ``resbench``, counts once, as itself)."""
    folders = {folder.resolve(): name for name, folder in roots.items()}
    out = {}
    for name, folder in roots.items():
        for f in sorted(folder.rglob("*.py")):
            rel = f.relative_to(folder)
            if "__pycache__" in rel.parts or any(
                    (folder / Path(*rel.parts[:i])).resolve() in folders
                    for i in range(1, len(rel.parts))):
                continue
            parts = [name, *rel.with_suffix("").parts]
            if parts[-1] == "__init__":
                parts.pop()
            out[".".join(parts)] = f
    return out


def _load_time_imports(tree: ast.Module):
    """Import statements that run when the module is imported (module docstring)."""
    stack = list(tree.body)
    while stack:
        node = stack.pop()
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)):
            continue
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            yield node
            continue
        stack.extend(ast.iter_child_nodes(node))


def _target(name: str, modules: set[str]) -> str | None:
    """The resbench module that importing ``name`` runs: itself, else its nearest package."""
    while name:
        if name in modules:
            return name
        name = name.rpartition(".")[0]
    return None


def import_graph(modules: dict[str, Path]) -> dict[str, dict[str, int]]:
    """Module → {imported resbench module: line of the first such import}."""
    names = set(modules)
    graph: dict[str, dict[str, int]] = {}
    for mod, path in modules.items():
        is_pkg = path.name == "__init__.py"
        edges: dict[str, int] = {}
        for node in _load_time_imports(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                wanted = [a.name for a in node.names]
            else:
                base = node.module or ""
                if node.level:
                    pkg = mod.split(".")
                    pkg = pkg if is_pkg else pkg[:-1]
                    pkg = pkg[:len(pkg) - (node.level - 1)]
                    base = ".".join([*pkg, base] if base else pkg)
                # ``from pkg import mod`` runs ``pkg.mod``; ``from mod import name``, ``mod``.
                wanted = [f"{base}.{a.name}" if f"{base}.{a.name}" in names else base
                          for a in node.names]
            for w in wanted:
                t = _target(w, names)
                if t is not None and t != mod:
                    edges.setdefault(t, node.lineno)
        graph[mod] = edges
    return graph


def circles(graph: dict[str, dict[str, int]]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    on_stack: set[str] = set()
    stack: list[str] = []
    out: list[list[str]] = []
    counter = 0
    for root in sorted(graph):
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = counter
        counter += 1
        stack.append(root)
        on_stack.add(root)
        while work:
            v, it = work[-1]
            w = next(it, None)
            if w is None:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[v])
                if low[v] == index[v]:
                    comp = []
                    while True:
                        x = stack.pop()
                        on_stack.discard(x)
                        comp.append(x)
                        if x == v:
                            break
                    if len(comp) > 1:
                        out.append(sorted(comp))
            elif w not in index:
                index[w] = low[w] = counter
                counter += 1
                stack.append(w)
                on_stack.add(w)
                work.append((w, iter(sorted(graph[w]))))
            elif w in on_stack:
                low[v] = min(low[v], index[w])
    return sorted(out)


def describe(comp: list[str], graph: dict[str, dict[str, int]],
             modules: dict[str, Path]) -> str:
    """The imports that hold a circle together, one per line with file and line."""
    lines = [f"import circle among {', '.join(comp)}:"]
    for a in comp:
        for b, line in sorted(graph[a].items()):
            if b in comp:
                lines.append(f"  {modules[a].relative_to(REPO)}:{line}: {a} imports {b}")
    return "\n".join(lines)


def test_the_checker_finds_a_circle_and_reads_relative_and_lazy_imports(tmp_path):
    (tmp_path / "pkg").mkdir()
    (tmp_path / "pkg" / "__init__.py").write_text("")
    (tmp_path / "pkg" / "a.py").write_text("from pkg import b\n")
    (tmp_path / "pkg" / "b.py").write_text(
        "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from .c import X\n")
    (tmp_path / "pkg" / "c.py").write_text("import pkg.a as a\n")
    (tmp_path / "pkg" / "d.py").write_text("def f():\n    from pkg import e\n")
    (tmp_path / "pkg" / "e.py").write_text("from pkg.d import f\nclass K:\n    import pkg.c\n")
    (tmp_path / "setup.cfg").write_text("[options]\npackage_dir =\n    pkg = pkg\n")
    mods = module_files(package_roots(tmp_path))
    graph = import_graph(mods)
    assert graph["pkg.a"] == {"pkg.b": 1}
    assert graph["pkg.b"] == {"pkg.c": 3}
    assert graph["pkg.d"] == {}                      # a function's import is lazy: not counted
    assert graph["pkg.e"] == {"pkg.d": 1, "pkg.c": 3}
    assert circles(graph) == [["pkg.a", "pkg.b", "pkg.c"]]


def test_no_import_circle_among_resbench_modules():
    modules = module_files(package_roots())
    assert "resbench.leaderboard.schema" in modules and "resbench.tasks.sim" in modules
    graph = import_graph(modules)
    found = circles(graph)
    assert not found, "\n".join(describe(c, graph, modules) for c in found)


ENGINE_MODULES = ("pybullet", "sapien", "mani_skill")
"""The physics engines' packages (and ManiSkill, which imports SAPIEN): only
``resbench.tasks.sim`` may import them."""


def test_no_module_outside_the_engine_boundary_imports_an_engine():
    """Every import, at any depth (function bodies too), of every module outside
    ``tasks/sim/`` — the design keeps the engines behind that boundary."""
    offenders = []
    for name, path in module_files(package_roots()).items():
        if name.startswith("resbench.tasks.sim"):
            continue
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            mods = [a.name for a in node.names] if isinstance(node, ast.Import) else \
                [node.module or ""] if isinstance(node, ast.ImportFrom) and not node.level else []
            offenders += [f"{path}:{node.lineno}: {m}" for m in mods
                          if m.split(".")[0] in ENGINE_MODULES]
    assert not offenders, "engine imports outside tasks/sim/:\n" + "\n".join(offenders)
