"""Engine boundary: pick an engine by name, in one place.

Importing this package imports **no** engine; :func:`make_engine` imports the engine module on
first use. ``engine_version`` reads the installed package's metadata without importing it.

>>> from resbench.tasks.sim import make_engine
>>> engine = make_engine("pybullet", dt=1e-3)   # doctest: +SKIP
"""

from __future__ import annotations

import difflib
import importlib
import importlib.metadata

from resbench.tasks.sim.base import (
    Camera,
    Contact,
    DuplicateNameError,
    Engine,
    SOLVERS,
    RenderUnavailable,
    UnknownNameError,
)

#: Engine names accepted by :func:`make_engine` (``--backend``).
ENGINES = ("pybullet", "sapien")

# name -> ("module:class", distribution whose version identifies the engine)
_ENTRY_POINTS: dict[str, tuple[str, str]] = {
    "pybullet": ("resbench.tasks.sim.pybullet_engine:PyBulletEngine", "pybullet"),
    "sapien": ("resbench.tasks.sim.sapien_engine:SapienEngine", "sapien"),
}
assert tuple(_ENTRY_POINTS) == ENGINES


class UnknownEngineError(ValueError):
    """An engine name that is not one of :data:`ENGINES`."""


def _resolve(name: str) -> tuple[str, str]:
    try:
        return _ENTRY_POINTS[name]
    except (KeyError, TypeError):
        close = difflib.get_close_matches(str(name).lower(), ENGINES, n=2, cutoff=0.4)
        hint = f" Did you mean {' or '.join(repr(c) for c in close)}?" if close else ""
        raise UnknownEngineError(
            f"unknown engine {name!r}.{hint} Available engines: {', '.join(ENGINES)}."
        ) from None


def check_engine_name(name: str) -> str:
    """``name`` if it is an engine of :data:`ENGINES`, else ``UnknownEngineError`` with close
    names (nothing is imported)."""
    _resolve(name)
    return name


def engine_class(name: str) -> type[Engine]:
    """The :class:`Engine` subclass for ``name`` (imports that engine's module)."""
    entry, _ = _resolve(name)
    module_name, attr = entry.split(":")
    return getattr(importlib.import_module(module_name), attr)


def make_engine(name: str, dt: float = 1e-3, render: bool = False,
                solver: str | None = None, solver_iterations: int | None = None) -> Engine:
    """Create an empty world on engine ``name`` with physics step ``dt`` seconds, constraint
    ``solver`` and ``solver_iterations`` (``Engine.__init__``; None = the engine's default).

    Raises:
        UnknownEngineError: ``name`` is not in :data:`ENGINES` (the message suggests close names).
        RenderUnavailable: ``render=True`` on a machine where this engine cannot render.
    """
    return engine_class(name)(dt=dt, render=render, solver=solver,
                              solver_iterations=solver_iterations)


def engine_version(name: str) -> str:
    """Installed version of the engine's package, read from metadata (no engine import)."""
    _, dist = _resolve(name)
    return importlib.metadata.version(dist)


__all__ = [
    "ENGINES",
    "Camera",
    "Contact",
    "DuplicateNameError",
    "Engine",
    "RenderUnavailable",
    "SOLVERS",
    "UnknownEngineError",
    "UnknownNameError",
    "check_engine_name",
    "engine_class",
    "engine_version",
    "make_engine",
]
