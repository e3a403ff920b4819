"""Record fingerprints: a short replay that tells whether today's code would change a record.

A record keeps the full identity of the code that made it (``resbench.provenance``). Any edit of
any source file changes that identity, yet most edits — a module moved, a function split, a
docstring — change no number. The fingerprint tells the two apart by running the record's own
request again, briefly, and comparing what comes out.

Recipe ``resbench.fingerprint/1`` for a record of (task, method, engine, seed, overrides):

1. the same request with a budget of ``Method.fingerprint_episodes`` training episodes (the
   fewest that include a few of the learner's updates; 0 for a fixed method) and the protocol's
   ``eval_episodes = curve_episodes = 2`` (the first two episodes of the record's own
   evaluation set: the stream is prefix-stable);
2. run by ``resbench.runner.run_cell`` with a fresh checkpoint folder, demonstrations and
   teacher datasets taken from a cache of this code's own (``fingerprint-<source hash>``
   under ``${RESBENCH_CACHE:-~/.cache/resbench}``), so a change of a demonstrator is seen (20–40
   MB a code version; the folders of codes no longer checked out can be deleted at any time);
3. digested in three parts: the evaluation episodes (seed, success, return, length, metrics:
   every float exactly), the curve points (timing fields left out), and the trained policy's
   tensors (names, dtypes, shapes and bytes of every ``.safetensors`` file it saved).

The digest of the record's own code is stored in the record (``fingerprint``) when it is made
or, for a record current by its code, sealed by ``benchmark records check``. Checking a record
under other code replays the recipe there: the same digest adds that code to the record's
``equivalent_code`` (the record is current under it, ``records.is_current_code``), another
digest says which part moved, and the record stays stale.

What it sees: every number the first updates, the prior's fit, the env, the controller and
the evaluation touch. What it cannot see: a change that acts only later in a run (a schedule
past the first updates, checkpoint scoring at the end). Digests compare on one platform and
library set: the versions are part of the code identity, and floats are compared exactly.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import os
import struct
import tempfile
from pathlib import Path
from typing import Iterator

from resbench.cell import Cell, ResolvedCell, resolve_cell
from resbench.provenance import code_identity, source_hash
from resbench.results.hashing import canonical_json
from resbench.results.records import validate_record
from resbench.runner import Progress, build_method, build_task_config, run_cell

RECIPE = "resbench.fingerprint/1"
"""Bump when what the fingerprint runs or digests changes (old digests then never match)."""
EVAL_EPISODES = 2
"""Evaluation episodes of a fingerprint run (the first ones of the record's own set)."""
_TIMING = ("time", "_s", "per_s")
"""Curve-point keys that hold timings (left out of the digest: they differ run to run)."""


class FingerprintError(RuntimeError):
    """A record's fingerprint cannot be computed (its request no longer resolves, its run
    failed)."""


def request_of(rec: dict) -> Cell:
    """The request a record was made for (``Cell``)."""
    return Cell.from_dict(rec["cell"])


def fingerprint_cell(request: Cell) -> ResolvedCell:
    """The fingerprint run of ``request`` (recipe step 1), resolved on today's code."""
    rc = resolve_cell(request)
    _, task_cfg = build_task_config(rc)
    steps = task_cfg.episode_steps
    n = build_method(rc).fingerprint_episodes(steps) if rc.method["learns"] else 0
    overrides = {k: dict(v) for k, v in request.overrides.items()}
    overrides["protocol"] = {**overrides.get("protocol", {}),
                             "eval_episodes": EVAL_EPISODES, "curve_episodes": EVAL_EPISODES}
    return resolve_cell(dataclasses.replace(request, train_episodes=n, overrides=overrides))


@contextlib.contextmanager
def _own_cache() -> Iterator[None]:
    """Point ``RESBENCH_CACHE`` at this code's fingerprint cache for the block (recipe step 2;
    worker processes inherit it)."""
    base = Path(os.environ.get("RESBENCH_CACHE", os.path.join(os.path.expanduser("~"),
                                                               ".cache", "resbench")))
    old = os.environ.get("RESBENCH_CACHE")
    os.environ["RESBENCH_CACHE"] = str(base / f"fingerprint-{source_hash()}")
    try:
        yield
    finally:
        if old is None:
            os.environ.pop("RESBENCH_CACHE", None)
        else:
            os.environ["RESBENCH_CACHE"] = old


def tensors_digest(folder: Path) -> str | None:
    """SHA-256 over every ``.safetensors`` file under ``folder`` (sorted by relative path):
    each tensor's name, dtype, shape and bytes, read from the header without unpickling or
    importing torch; ``None`` when there is none. The header's free-form ``__metadata__`` is
    left out."""
    files = sorted(Path(folder).rglob("*.safetensors"))
    if not files:
        return None
    h = hashlib.sha256()
    for f in files:
        raw = f.read_bytes()
        (n,) = struct.unpack("<Q", raw[:8])
        header = json.loads(raw[8:8 + n])
        data = raw[8 + n:]
        h.update(f.relative_to(folder).as_posix().encode() + b"\0")
        for name in sorted(k for k in header if k != "__metadata__"):
            t = header[name]
            lo, hi = t["data_offsets"]
            h.update(canonical_json([name, t["dtype"], t["shape"]]).encode())
            h.update(data[lo:hi])
    return h.hexdigest()[:16]


def digest_parts(record: dict, weights: str | None) -> dict:
    """The three parts of recipe step 3 from a fingerprint run's record."""
    episodes = [[e["seed"], bool(e["success"]), e["return"], e["length"], e["metrics"]]
                for e in record["episodes"]]
    curve = [{k: v for k, v in p.items() if not any(t in k for t in _TIMING)}
             for p in record["curve"]]
    h = lambda obj: hashlib.sha256(canonical_json(obj).encode()).hexdigest()[:16]  # noqa: E731
    return {"episodes": h(episodes), "curve": h(curve), "weights": weights}


def compute(request: Cell) -> dict:
    """The fingerprint of ``request`` on today's code: ``{"recipe", "seed", "train_episodes",
    "eval_episodes", "digest", "parts"}`` (``FingerprintError`` if it cannot be run)."""
    try:
        frc = fingerprint_cell(request)
    except Exception as e:  # noqa: BLE001 — any failure to resolve is reported, not raised on
        raise FingerprintError(f"{request.key}: its request no longer resolves: "
                               f"{type(e).__name__}: {e}") from None
    with tempfile.TemporaryDirectory(prefix="resbench-fingerprint-") as work, _own_cache():
        try:
            rec = run_cell(frc, work_dir=Path(work))
        except Exception as e:  # noqa: BLE001
            raise FingerprintError(f"{request.key}: its fingerprint run failed: "
                                   f"{type(e).__name__}: {e}") from None
        parts = digest_parts(rec, tensors_digest(Path(work)))
    return {"recipe": RECIPE, "seed": request.seed, "train_episodes": frc.cell.train_episodes,
            "eval_episodes": EVAL_EPISODES, "parts": parts,
            "digest": hashlib.sha256(canonical_json(parts).encode()).hexdigest()[:16]}


def run_sealed(cell: ResolvedCell | Cell, work_dir: Path | None = None,
               progress: Progress | None = None, keep_policy: bool = False) -> dict:
    """``resbench.runner.run_cell``, then the record's fingerprint on this code (a short second
    run, ``compute``): the cell function of ``benchmark run``, sweeps and studies, so that a
    later change that alters no number keeps the record current (``benchmark records
    check``). A fingerprint that cannot be computed costs the run nothing: the record is kept
    without one, the reason in ``extra.fingerprint_error`` (``records check`` then calls it
    unchecked once the code changes)."""
    rc = cell if isinstance(cell, ResolvedCell) else resolve_cell(cell)
    record = run_cell(rc, work_dir=work_dir, progress=progress, keep_policy=keep_policy)
    policy = record.pop("_policy", None)
    try:
        record["fingerprint"] = compute(rc.cell)
    except FingerprintError as e:
        record["extra"] = {**record["extra"], "fingerprint_error": str(e)}
    record = validate_record(record)
    if keep_policy:
        record["_policy"] = policy
    return record


def differing_parts(a: dict, b: dict) -> list[str]:
    """Names of the parts in which two fingerprints differ (all when the recipes differ)."""
    if a.get("recipe") != b.get("recipe") or a.get("train_episodes") != b.get("train_episodes"):
        return ["recipe"]
    return [k for k in sorted(set(a["parts"]) | set(b["parts"]))
            if a["parts"].get(k) != b["parts"].get(k)]


def equivalent_entry(fp: dict, checked: str) -> dict:
    """An ``equivalent_code`` entry: today's code identity, the date, and the digest."""
    code = code_identity()
    return {"source_hash": code["source_hash"], "versions": code["versions"],
            "git_commit": code["git_commit"], "git_dirty": code["git_dirty"],
            "checked": checked, "digest": fp["digest"]}
