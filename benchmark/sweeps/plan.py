"""A sweep's plan: every cell resolved once, with the state of its record under ``--out``."""

from __future__ import annotations

from pathlib import Path
from typing import Callable, NamedTuple

from resbench.cell import Cell, ResolvedCell, resolve_cell
from resbench.provenance import code_identity
from resbench.results.records import record_status
from resbench.sweeps.spec import SweepError, SweepSpec, expand

Resolver = Callable[[Cell], ResolvedCell]


def sweep_resolver(cell: Cell) -> ResolvedCell:
    """The default resolver of sweeps: ``resolve_cell`` with fixed methods' budget set to 0."""
    return resolve_cell(cell, fixed_budget_zero=True)


class Planned(NamedTuple):
    """One cell of a plan."""

    cell: ResolvedCell
    """The resolved cell."""
    status: str
    """One of ``resbench.results.records.STATUSES``."""
    detail: str
    """Why (the record's problem, or its success rate)."""


def resolve_all(spec: SweepSpec, resolver: Resolver = sweep_resolver,
                resolve_task: Callable[[str], str] = lambda t: t) -> list[ResolvedCell]:
    """Every cell of ``spec`` resolved; the first bad one is a ``SweepError`` naming it."""
    out: list[ResolvedCell] = []
    seen: set[str] = set()
    for cell in expand(spec, resolve_task):
        try:
            rc = resolver(cell)
        except (LookupError, ValueError) as e:
            raise SweepError(f"cell {cell.task}/{cell.method}/{cell.backend}/seed{cell.seed}: "
                             f"{e}") from None
        if rc.cell.key not in seen:  # e.g. a fixed method's cell, once per seed
            seen.add(rc.cell.key)
            out.append(rc)
    return out


def plan(spec: SweepSpec, out_dir: Path | str, resolver: Resolver = sweep_resolver,
         resolve_task: Callable[[str], str] = lambda t: t) -> list[Planned]:
    """``Planned(cell, status, detail)`` for every cell of ``spec``."""
    code = code_identity()
    return [Planned(rc, *record_status(out_dir, rc, code))
            for rc in resolve_all(spec, resolver, resolve_task)]
