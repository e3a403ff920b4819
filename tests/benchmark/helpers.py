"""Synthetic result records for tests: small, valid (they pass ``validate_record``), explicit."""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

from resbench.cell import Cell, ResolvedCell
from resbench.protocol import Protocol
from resbench.provenance import code_identity
from resbench.results.records import SCHEMA, record_path, validate_record, write_json_atomic


def synthetic_cell(*, task: str = "block-insertion-v1", method: str = "promp",
                   backend: str = "pybullet", seed: int = 0, train_episodes: int | None = None,
                   eval_episodes: int = 2, task_config: dict | None = None,
                   method_config: dict | None = None, overrides: dict | None = None
                   ) -> ResolvedCell:
    """A resolved cell with small made-up specs (``promp`` is fixed, other methods learn)."""
    learns = method != "promp"
    budget = (30 if learns else 0) if train_episodes is None else train_episodes
    protocol = Protocol(eval_episodes=eval_episodes, curve_episodes=1)
    return ResolvedCell(
        cell=Cell(task=task, method=method, backend=backend, seed=seed, train_episodes=budget,
                  overrides=dict(overrides or {})),
        task={"id": task, "version": 1, "spec": {"id": task}, "config": dict(task_config or {})},
        method={"name": method, "entry_point": "tests:fake", "learns": learns,
                "config": dict(method_config or {})},
        protocol=protocol.to_dict())


def synthetic_record(*, successes: Sequence[bool] = (True, False),
                     curve: Sequence[tuple[int, float]] = (), status: str = "ok",
                     git_commit: str = "0123456789abcdef", **cell_kw) -> dict:
    """A record that passes ``validate_record``.

    Args:
        successes: outcome of each evaluation episode (the protocol's set has this many);
            ``success_rate`` is their mean.
        curve: ``(train_episodes, success_rate)`` points below the budget; the final point (the
            score at the budget) is added.
        status: ``"ok"`` or ``"failed"`` (a failed record carries an error message).
        cell_kw: passed to ``synthetic_cell``.
    """
    rc = synthetic_cell(eval_episodes=max(len(successes), 1), **cell_kw)
    seeds = rc.protocol_obj.eval_seeds(rc.cell.seed)
    failed = status == "failed"
    eps = [] if failed else [
        {"index": i, "seed": seeds[i], "success": bool(s), "return": float(s), "length": 50,
         "metrics": {"pos_error_mm": 0.5 if s else 8.0}} for i, s in enumerate(successes)]
    rate = 0.0 if failed else sum(map(bool, successes)) / len(successes)
    points = [] if failed else [
        {"train_episodes": int(t), "success_rate": float(r), "eval_episodes": 1}
        for t, r in curve] + [{"train_episodes": rc.cell.train_episodes, "success_rate": rate,
                              "eval_episodes": len(eps)}]
    code = dict(code_identity(), git_commit=git_commit, git_dirty=False)
    rec = {
        "schema": SCHEMA, "status": status, **rc.to_dict(), "code": code,
        "engine": {"name": rc.cell.backend, "version": "0"},
        "episodes": eps, "success_rate": rate, "curve": points, "extra": {},
        "wall_time_s": 1.0, "created": "2024-01-01T00:00:00Z",
        "error": {"type": "RuntimeError", "message": "boom", "traceback": ""} if failed else None,
    }
    return validate_record(rec)


def write_record(root: Path | str, rec: dict) -> Path:
    """Write ``rec`` where a sweep would put it under ``root``; return the path."""
    return write_json_atomic(record_path(root, Cell.from_dict(rec["cell"])), rec)
