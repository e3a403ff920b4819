"""A sweep's plan: every cell resolved once, with the state of its record under ``--out``."""

from __future__ import annotations

from pathlib import Path
from typing import Callable, NamedTuple, Sequence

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


def resolve_sweeps(specs: Sequence[SweepSpec], resolver: Resolver = sweep_resolver,
                   resolve_task: Callable[[str], str] = lambda t: t) -> list[ResolvedCell]:
    """The cells of several sweeps (``resolve_all`` of each), seed by seed and, within a seed,
    in the sweeps' order; a cell that several sweeps name is kept once (it is one record)."""
    cells: list[ResolvedCell] = []
    seen: set[str] = set()
    for spec in specs:
        for rc in resolve_all(spec, resolver, resolve_task):
            if rc.cell.key not in seen:
                seen.add(rc.cell.key)
                cells.append(rc)
    return sorted(cells, key=lambda rc: rc.cell.seed)     # stable: the sweeps' order in a seed


def plan_cells(cells: Sequence[ResolvedCell], out_dir: Path | str) -> list[Planned]:
    """``Planned(cell, status, detail)`` for each of ``cells``, in their order."""
    code = code_identity()
    return [Planned(rc, *record_status(out_dir, rc, code)) for rc in cells]


def plan(spec: SweepSpec, out_dir: Path | str, resolver: Resolver = sweep_resolver,
         resolve_task: Callable[[str], str] = lambda t: t) -> list[Planned]:
    """``Planned(cell, status, detail)`` for every cell of ``spec``."""
    return plan_cells(resolve_all(spec, resolver, resolve_task), out_dir)
