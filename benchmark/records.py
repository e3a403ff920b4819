"""Result records: one JSON file per cell (task, method, backend, seed, config hash).

A record is written atomically (temp file in the same directory + fsync + rename), so a reader
sees either no file or a whole one. ``validate_record`` checks the schema, so a sweep can tell a
finished cell from a missing, partial or corrupt one and rerun only what is needed.

Record layout (``schema = "resbench.record/1"``)::

    {
      "schema": "resbench.record/1",
      "status": "ok" | "failed",
      "cell": {"task": "block-insertion-v1", "method": "promp", "backend": "pybullet",
               "seed": 0, "config_hash": "…12 hex…", "episodes": 20, "overrides": {…}},
      "task": {"id": …, "version": 1, "spec": {…}, "spec_hash": …},
      "method": {"name": …, "config": {…}},
      "backend": {"name": …, "version": …},
      "episodes": [{"index", "seed", "success", "return", "final_pos_error_mm",
                    "final_ori_error_deg", "length"}, …],     # final evaluation episodes
      "success_rate": float,                                    # over "episodes"
      "curve": [{"train_episodes": int, "success_rate": float, "eval_episodes": int}, …],
      "versions": {package: version}, "git_commit": str | null,
      "wall_time_s": float, "created": ISO-8601 UTC,
      "error": null | {"type", "message", "traceback"}
    }
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from resbench.tasks.atomic import atomic_write

SCHEMA = "resbench.record/1"


class RecordError(ValueError):
    """A record file is missing, unreadable, or does not follow the schema."""


def canonical_json(obj: Any) -> str:
    """Deterministic JSON (sorted keys, no whitespace) used for hashing."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=False)


def short_hash(obj: Any, n: int = 12) -> str:
    """First ``n`` hex digits of the SHA-256 of ``canonical_json(obj)``."""
    return hashlib.sha256(canonical_json(obj).encode()).hexdigest()[:n]


@dataclass(frozen=True)
class Cell:
    """One unit of work: a method trained/evaluated on a task with one engine and one seed."""

    task: str
    """Canonical versioned task id, e.g. ``block-insertion-v1`` (aliases resolved by the caller)."""
    method: str
    """Registered method name, e.g. ``promp``."""
    backend: str
    """Physics engine name: ``pybullet`` or ``sapien``."""
    seed: int
    """Root seed of the cell; every random draw of the run derives from it."""
    episodes: int
    """Episodes: evaluation episodes for non-learning methods, training episodes for learners."""
    overrides: dict = field(default_factory=dict)
    """Config overrides ``{"task": {...}, "method": {...}}``, part of the config hash."""

    @property
    def config_hash(self) -> str:
        """Hash of everything but the seed: cells of one configuration share it."""
        d = asdict(self)
        d.pop("seed")
        return short_hash(d)

    @property
    def key(self) -> str:
        return f"{self.task}/{self.method}/{self.backend}/seed{self.seed}-{self.config_hash}"

    def to_dict(self) -> dict:
        d = asdict(self)
        d["config_hash"] = self.config_hash
        return d

    @staticmethod
    def from_dict(d: dict) -> "Cell":
        known = {"task", "method", "backend", "seed", "episodes", "overrides"}
        if not isinstance(d, dict):
            raise RecordError(f"a cell is a JSON object, got {type(d).__name__}")
        extra = set(d) - known - {"config_hash"}
        if extra:
            raise RecordError(f"unknown cell fields {sorted(extra)}; expected {sorted(known)}")
        missing = known - {"overrides"} - set(d)
        if missing:
            raise RecordError(f"cell lacks fields {sorted(missing)}")
        types = {"task": str, "method": str, "backend": str, "seed": int, "episodes": int,
                 "overrides": dict}
        for k, t in types.items():
            if k in d and (not isinstance(d[k], t) or isinstance(d[k], bool)):
                raise RecordError(f"cell field {k!r} must be {t.__name__}, got {d[k]!r}")
        cell = Cell(**{k: d[k] for k in known if k in d})
        if "config_hash" in d and d["config_hash"] != cell.config_hash:
            raise RecordError(
                f"cell config_hash {d['config_hash']} does not match its contents "
                f"({cell.config_hash}): the record was edited or written by another version")
        return cell


def record_path(out_dir: Path | str, cell: Cell) -> Path:
    """Where the record of ``cell`` lives under ``out_dir``."""
    return Path(out_dir) / f"{cell.key}.json"


def write_json_atomic(path: Path | str, obj: Any) -> Path:
    """Write ``obj`` as JSON to ``path`` atomically (temp file + fsync + rename + dir fsync)."""
    with atomic_write(path) as f:
        json.dump(obj, f, indent=1, sort_keys=True, allow_nan=False)
        f.write("\n")
    return Path(path)


_EPISODE_KEYS = {"index", "seed", "success", "return", "final_pos_error_mm",
                 "final_ori_error_deg", "length"}


def validate_record(rec: Any) -> dict:
    """Return ``rec`` if it follows the schema, else raise ``RecordError`` saying what is wrong."""
    if not isinstance(rec, dict):
        raise RecordError(f"a record is a JSON object, got {type(rec).__name__}")
    if rec.get("schema") != SCHEMA:
        raise RecordError(f"schema is {rec.get('schema')!r}, expected {SCHEMA!r}")
    required = {"status", "cell", "task", "method", "backend", "episodes", "success_rate",
                "curve", "versions", "git_commit", "wall_time_s", "created", "error"}
    missing = required - set(rec)
    if missing:
        raise RecordError(f"record lacks fields {sorted(missing)}")
    Cell.from_dict(rec["cell"])
    if rec["status"] not in ("ok", "failed"):
        raise RecordError(f"status is {rec['status']!r}, expected 'ok' or 'failed'")
    if rec["status"] == "failed":
        if not isinstance(rec["error"], dict) or "message" not in rec["error"]:
            raise RecordError("a failed record must carry error.message")
        return rec
    eps = rec["episodes"]
    if not isinstance(eps, list) or not eps:
        raise RecordError("an ok record must list at least one episode")
    for i, e in enumerate(eps):
        if not isinstance(e, dict) or not _EPISODE_KEYS <= set(e):
            raise RecordError(f"episode {i} lacks fields {sorted(_EPISODE_KEYS - set(e or {}))}")
    sr = rec["success_rate"]
    if not isinstance(sr, (int, float)) or not 0.0 <= sr <= 1.0 or math.isnan(sr):
        raise RecordError(f"success_rate {sr!r} is not in [0, 1]")
    expected = sum(bool(e["success"]) for e in eps) / len(eps)
    if abs(expected - sr) > 1e-9:
        raise RecordError(f"success_rate {sr} does not match its episodes ({expected})")
    if not isinstance(rec["curve"], list):
        raise RecordError("curve must be a list of points")
    for c in rec["curve"]:
        if not isinstance(c, dict) or not {"train_episodes", "success_rate",
                                           "eval_episodes"} <= set(c):
            raise RecordError(f"curve point {c} lacks train_episodes/success_rate/eval_episodes")
        if not isinstance(c["train_episodes"], int) or not (
                isinstance(c["success_rate"], (int, float)) and 0 <= c["success_rate"] <= 1):
            raise RecordError(f"curve point {c}: train_episodes must be an integer and "
                              f"success_rate in [0, 1]")
    return rec


def load_record(path: Path | str) -> dict:
    """Read and validate one record; ``RecordError`` names the file and the problem."""
    path = Path(path)
    try:
        rec = json.loads(path.read_text())
    except FileNotFoundError:
        raise RecordError(f"{path}: no such record") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise RecordError(f"{path}: unreadable or partial JSON ({e})") from None
    try:
        return validate_record(rec)
    except RecordError as e:
        raise RecordError(f"{path}: {e}") from None


def iter_records(root: Path | str, include_failed: bool = False):
    """Yield ``(path, record)`` for every record under ``root`` (sorted by path).

    By default only valid ``ok`` records. With ``include_failed``, also ``failed`` records and,
    as ``(path, None)``, files that are not valid records. Hidden files and anything under a
    hidden directory (temp files, ``.work/`` checkpoints) are never visited.
    """
    root = Path(root)
    for p in sorted(root.rglob("*.json")):
        if any(part.startswith(".") for part in p.relative_to(root).parts):
            continue
        try:
            rec = load_record(p)
        except RecordError:
            if include_failed:
                yield p, None
            continue
        if rec["status"] == "ok" or include_failed:
            yield p, rec
