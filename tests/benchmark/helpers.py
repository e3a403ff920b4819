"""Synthetic result records for tests: small, valid (they pass ``validate_record``), explicit."""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

from resbench.records import SCHEMA, Cell, record_path, validate_record, write_json_atomic


def synthetic_record(*, task: str = "block-insertion-v1", method: str = "promp",
                     backend: str = "pybullet", seed: int = 0,
                     successes: Sequence[bool] = (True, False),
                     curve: Sequence[tuple[int, float]] = (),
                     episodes: int | None = None, overrides: dict | None = None,
                     status: str = "ok") -> dict:
    """A record that passes ``validate_record``.

    Args:
        successes: outcome of each final evaluation episode; ``success_rate`` is their mean.
        curve: ``(train_episodes, success_rate)`` points of the learning curve (empty for
            non-learning methods such as ``promp``).
        episodes: the cell's episode budget; default: the last curve point, else
            ``len(successes)``.
        status: ``"ok"`` or ``"failed"`` (a failed record carries an error message).
    """
    if episodes is None:
        episodes = curve[-1][0] if curve else len(successes)
    cell = Cell(task=task, method=method, backend=backend, seed=seed, episodes=episodes,
                overrides=dict(overrides or {}))
    eps = [{"index": i, "seed": 1000 * seed + i, "success": bool(s), "return": float(s),
            "final_pos_error_mm": 0.5 if s else 8.0, "final_ori_error_deg": 1.0,
            "length": 50} for i, s in enumerate(successes)]
    failed = status == "failed"
    rec = {
        "schema": SCHEMA,
        "status": status,
        "cell": cell.to_dict(),
        "task": {"id": task, "version": 1, "spec": {}, "spec_hash": "0" * 12},
        "method": {"name": method, "config": {}},
        "backend": {"name": backend, "version": "0"},
        "episodes": eps,
        "success_rate": sum(map(bool, successes)) / len(successes) if successes else 0.0,
        "curve": [{"train_episodes": int(t), "success_rate": float(r), "eval_episodes": 10}
                  for t, r in curve],
        "versions": {"resbench": "0.1.0"},
        "git_commit": None,
        "wall_time_s": 1.0,
        "created": "2024-01-01T00:00:00Z",
        "error": {"type": "RuntimeError", "message": "boom", "traceback": ""} if failed else None,
    }
    return validate_record(rec)


def write_record(root: Path | str, rec: dict) -> Path:
    """Write ``rec`` where a sweep would put it under ``root``; return the path."""
    return write_json_atomic(record_path(root, Cell.from_dict(rec["cell"])), rec)
