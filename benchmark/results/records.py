"""Result records: one JSON file per cell, keyed by what produced it.

A record is written atomically (temp file in the same directory + fsync + rename), so a reader
sees either no file or a whole one. Its path is ``OUT/<cell.key>.json``
(``<task>/<method>/<backend>/seed<k>-<key_hash>.json``, ``key_hash`` = the request without the
seed); what it holds is compared by ``spec_hash`` (the fully resolved spec, defaults included,
and the protocol) and by its code identity. ``record_status`` tells a current record from a
stale one (made from another resolved spec or other code), a failed or corrupt one, or none.

Layout (``schema = "resbench.record/2"``)::

    {
      "schema": "resbench.record/2", "status": "ok" | "failed",
      "cell": {"task", "method", "backend", "seed", "train_episodes", "overrides", "key_hash"},
      "spec": {"task": {"id", "version", "spec", "config"}, "method": {"name", "entry_point",
               "learns", "config"}, "protocol": {"name", "version", ...}, "backend",
               "train_episodes"},
      "spec_hash": "…12 hex…",
      "code": {"resbench", "source_hash", "git_commit", "git_dirty", "versions"},
      "engine": {"name", "version"},
      "episodes": [{"index", "seed", "success", "return", "length", "metrics": {…}}, …],
      "success_rate": float,                 # over "episodes": the protocol's evaluation set
      "curve": [{"train_episodes", "success_rate", "eval_episodes", …}, …],  # last = the score
      "extra": {…}, "wall_time_s": float, "created": ISO-8601 UTC,
      "error": null | {"type", "message", "traceback"},
      # optional (resbench.results.fingerprint):
      "fingerprint": {"recipe", "seed", "train_episodes", "eval_episodes", "digest", "parts"},
      "equivalent_code": [{"source_hash", "versions", "git_commit", "checked", "digest"}, …]
    }

A record is *current* for a cell when its spec identity (``resbench.cell.spec_identity``: the
resolved spec without code locations) is the cell's and it was made by today's code — its own
``code``, or one of its ``equivalent_code`` entries: codes under which its fingerprint (a short
replay of its training and evaluation) came out the same (``benchmark records check``). A
refactor that changes no number thus keeps records current once checked; one that changes a
number makes the replay differ, and the record stays stale.

``metrics`` holds the task's own end-of-episode metrics (the task's ``metrics`` names); the
generic layers know no particular task. An ok record's episode seeds must be exactly the
protocol's evaluation set for its seed (``validate_record`` checks it).
"""

from __future__ import annotations

import datetime as _dt
import json
import math
import re
from pathlib import Path
from typing import Any, Iterator

from resbench.cell import Cell, CellError, ResolvedCell, spec_identity
from resbench.protocol import ProtocolError
from resbench.provenance import code_difference, code_identity, same_code
from resbench.results.hashing import canonical_json, short_hash  # noqa: F401 (re-exported)
from resbench.core.atomic import atomic_write

SCHEMA = "resbench.record/2"
RECORD_NAME_RE = re.compile(r"^seed\d+-[0-9a-f]{12}\.json$")
"""File names of records; other JSON files under a results directory are not records."""
STATUSES = ("done", "missing", "stale", "corrupt", "failed")
"""``record_status`` results: ``done`` (valid ok record of this spec and code) is skipped."""


class RecordError(ValueError):
    """A record file is missing, unreadable, or does not follow the schema."""


def record_path(out_dir: Path | str, cell: Cell) -> Path:
    """Where the record of ``cell`` lives under ``out_dir``."""
    return Path(out_dir) / f"{cell.key}.json"


def write_json_atomic(path: Path | str, obj: Any) -> Path:
    """Write ``obj`` as JSON to ``path`` atomically (temp file + fsync + rename + dir fsync)."""
    with atomic_write(path) as f:
        json.dump(obj, f, indent=1, sort_keys=True, allow_nan=False)
        f.write("\n")
    return Path(path)


def now_utc() -> str:
    return _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")


_EPISODE_KEYS = {"index", "seed", "success", "return", "length", "metrics"}
_REQUIRED = {"schema", "status", "cell", "spec", "spec_hash", "code", "engine", "episodes",
             "success_rate", "curve", "extra", "wall_time_s", "created", "error"}


def _num(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def validate_record(rec: Any) -> dict:
    """Return ``rec`` if it follows the schema, else raise ``RecordError`` saying what is wrong."""
    if not isinstance(rec, dict):
        raise RecordError(f"a record is a JSON object, got {type(rec).__name__}")
    if rec.get("schema") != SCHEMA:
        raise RecordError(f"schema is {rec.get('schema')!r}, expected {SCHEMA!r} (a record of "
                          f"another ResBench version: rerun the cell)")
    missing = _REQUIRED - set(rec)
    if missing:
        raise RecordError(f"record lacks fields {sorted(missing)}")
    try:
        rc = ResolvedCell.from_dict(rec)
        protocol = rc.protocol_obj
    except (CellError, ProtocolError, TypeError) as e:
        raise RecordError(str(e)) from None
    if rec["status"] not in ("ok", "failed"):
        raise RecordError(f"status is {rec['status']!r}, expected 'ok' or 'failed'")
    if not isinstance(rec["code"], dict) or "source_hash" not in rec["code"]:
        raise RecordError("code must be an object with source_hash, versions, git_commit")
    _validate_fingerprint_fields(rec)
    if rec["status"] == "failed":
        if not isinstance(rec["error"], dict) or "message" not in rec["error"]:
            raise RecordError("a failed record must carry error.message")
        return rec
    eps = rec["episodes"]
    if not isinstance(eps, list) or not eps:
        raise RecordError("an ok record must list its evaluation episodes")
    for i, e in enumerate(eps):
        if not isinstance(e, dict) or not _EPISODE_KEYS <= set(e):
            raise RecordError(f"episode {i} lacks fields "
                              f"{sorted(_EPISODE_KEYS - set(e if isinstance(e, dict) else {}))}")
        if not isinstance(e["metrics"], dict) or not all(_num(v) for v in e["metrics"].values()):
            raise RecordError(f"episode {i}: metrics must map names to finite numbers")
    expected_seeds = protocol.eval_seeds(rc.cell.seed)
    if [e["seed"] for e in eps] != expected_seeds:
        raise RecordError(f"the episodes are not the protocol's evaluation set for seed "
                          f"{rc.cell.seed} ({len(eps)} episodes, {len(expected_seeds)} expected)")
    sr = rec["success_rate"]
    if not _num(sr) or not 0.0 <= sr <= 1.0:
        raise RecordError(f"success_rate {sr!r} is not in [0, 1]")
    if abs(sum(bool(e["success"]) for e in eps) / len(eps) - sr) > 1e-9:
        raise RecordError(f"success_rate {sr} does not match its episodes")
    curve = rec["curve"]
    if not isinstance(curve, list) or not curve:
        raise RecordError("curve must list at least the final point")
    for c in curve:
        if not isinstance(c, dict) or not {"train_episodes", "success_rate",
                                           "eval_episodes"} <= set(c):
            raise RecordError(f"curve point {c!r} lacks train_episodes/success_rate/"
                              f"eval_episodes")
        if isinstance(c["train_episodes"], bool) or not isinstance(c["train_episodes"], int) \
                or not (_num(c["success_rate"]) and 0 <= c["success_rate"] <= 1):
            raise RecordError(f"curve point {c}: train_episodes must be an integer and "
                              f"success_rate in [0, 1]")
    last = curve[-1]
    if last["train_episodes"] != rc.cell.train_episodes or \
            last["eval_episodes"] != len(eps) or abs(last["success_rate"] - sr) > 1e-9:
        raise RecordError("the curve's last point must be the score: the full evaluation set "
                          "at the training budget")
    return rec


_FINGERPRINT_KEYS = {"recipe", "seed", "train_episodes", "eval_episodes", "digest", "parts"}


def _validate_fingerprint_fields(rec: dict) -> None:
    """The optional ``fingerprint`` and ``equivalent_code`` fields, when present, are well
    formed (``RecordError`` otherwise)."""
    fp = rec.get("fingerprint")
    if fp is not None:
        if not isinstance(fp, dict) or not _FINGERPRINT_KEYS <= set(fp) \
                or not isinstance(fp["digest"], str) or not isinstance(fp["parts"], dict):
            raise RecordError(f"fingerprint must be an object with {sorted(_FINGERPRINT_KEYS)} "
                              f"(digest a string, parts an object)")
    eq = rec.get("equivalent_code")
    if eq is not None:
        if not isinstance(eq, list) or not all(
                isinstance(e, dict) and isinstance(e.get("source_hash"), str)
                and isinstance(e.get("versions"), dict) for e in eq):
            raise RecordError("equivalent_code must list objects with source_hash and versions")
        if eq and fp is None:
            raise RecordError("equivalent_code needs the fingerprint it was checked against")


def is_current_code(rec: dict, code: dict) -> bool:
    """Whether ``rec`` stands for ``code``: made by it, or checked equivalent to it (its
    fingerprint replayed the same under ``code``; ``resbench.results.fingerprint``)."""
    return same_code(rec["code"], code) or any(
        same_code(e, code) for e in rec.get("equivalent_code") or ())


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


def iter_records(root: Path | str, include_failed: bool = False
                 ) -> Iterator[tuple[Path, dict | None]]:
    """Yield ``(path, record)`` for every record file under ``root`` (sorted by path).

    Only files named like records (``seed<k>-<hash>.json``) are visited, never anything under a
    hidden directory (``.work/`` checkpoints, temp files), so policy files and kept stale
    records (``*.json.stale-*``) are not read. By default only valid ``ok`` records; with
    ``include_failed`` also ``failed`` ones and, as ``(path, None)``, invalid files.
    """
    root = Path(root)
    for p in sorted(root.rglob("*.json")):
        rel = p.relative_to(root).parts
        if any(part.startswith(".") for part in rel) or not RECORD_NAME_RE.match(p.name):
            continue
        try:
            rec = load_record(p)
        except RecordError:
            if include_failed:
                yield p, None
            continue
        if rec["status"] == "ok" or include_failed:
            yield p, rec


def record_status(out_dir: Path | str, rc: ResolvedCell,
                  code: dict | None = None) -> tuple[str, str]:
    """``(status, detail)`` of ``rc``'s record under ``out_dir``; status in ``STATUSES``.

    ``stale``: a valid ok record of the same request, made from another resolved spec (a default
    changed) or by other code than ``code`` (default: this process's) that it was not checked
    equivalent to (``is_current_code``).
    """
    path = record_path(out_dir, rc.cell)
    if not path.exists():
        return "missing", "no record"
    try:
        rec = load_record(path)
        if Cell.from_dict(rec["cell"]) != rc.cell:
            raise RecordError(f"{path}: holds the record of another cell")
    except (RecordError, CellError) as e:
        return "corrupt", str(e)
    if rec["status"] != "ok":
        err = rec["error"]
        return "failed", f"{err.get('type', 'Error')}: {err['message']}"
    if spec_identity(rec["spec"]) != rc.spec_id:
        return "stale", (f"made from another resolved spec ({spec_identity(rec['spec'])}, now "
                         f"{rc.spec_id}): {spec_difference(rec['spec'], rc.spec)}")
    code = code if code is not None else code_identity()
    if not is_current_code(rec, code):
        hint = "" if rec.get("fingerprint") is None else \
            " (`benchmark records check` replays its fingerprint on today's code)"
        return "stale", f"made by other code: {code_difference(rec['code'], code)}{hint}"
    return "done", f"success {rec['success_rate']:.2f}"


def spec_difference(old: Any, new: Any, where: str = "") -> str:
    """The first few dotted paths where two resolved specs differ, with both values."""
    diffs: list[str] = []

    def walk(a: Any, b: Any, path: str) -> None:
        if len(diffs) >= 3:
            return
        if isinstance(a, dict) and isinstance(b, dict):
            for k in sorted(set(a) | set(b)):
                walk(a.get(k), b.get(k), f"{path}.{k}" if path else k)
        elif canonical_json(a) != canonical_json(b):
            diffs.append(f"{path}: {json.dumps(a)} -> {json.dumps(b)}")

    walk(old, new, where)
    return "; ".join(diffs) or "no difference"


def keep_stale(path: Path) -> Path:
    """Rename a stale record out of the way (never overwritten in place): ``<name>.stale-<created
    or now>``; it is no longer read as a record. Returns the new path."""
    try:
        created = json.loads(path.read_text()).get("created", "")
    except (OSError, json.JSONDecodeError, AttributeError):
        created = ""
    stamp = re.sub(r"[^0-9TZ]", "", str(created)) or re.sub(r"[^0-9TZ]", "", now_utc())
    target = path.with_name(f"{path.name}.stale-{stamp}")
    n = 1
    while target.exists():
        target = path.with_name(f"{path.name}.stale-{stamp}-{n}")
        n += 1
    path.rename(target)
    return target


def failed_record(rc: ResolvedCell, error: dict, wall_time_s: float,
                  engine_version: str | None = None) -> dict:
    """A valid ``"failed"`` record of ``rc``: no episodes, success rate 0, the error."""
    rec = {
        "schema": SCHEMA, "status": "failed", **rc.to_dict(), "code": code_identity(),
        "engine": {"name": rc.cell.backend, "version": engine_version},
        "episodes": [], "success_rate": 0.0, "curve": [], "extra": {},
        "wall_time_s": float(wall_time_s), "created": now_utc(),
        "error": {"type": str(error.get("type", "Error")), "message": str(error["message"]),
                  "traceback": str(error.get("traceback", ""))},
    }
    return validate_record(rec)
