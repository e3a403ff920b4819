"""``benchmark records check DIR``: which records still stand for today's code.

For every record under ``DIR`` (``records.iter_records``), one verdict:

- ``current``: made by today's code, or already checked equivalent to it;
- ``sealed``: made by today's code without a fingerprint; its fingerprint is computed now and
  stored, so a later refactor can keep it current;
- ``checked``: made by other code; its fingerprint replayed on today's code gives the same
  digest, so today's code is added to its ``equivalent_code`` and the record is current;
- ``stale``: made by other code and its fingerprint differs (the parts that moved are named),
  or its resolved spec is no longer what its request resolves to (a default changed);
- ``unchecked``: made by other code with no fingerprint to replay against (records from before
  fingerprints, or a run without one): only a rerun can tell;
- ``unreplayable``: its request does not resolve today (a record made by ``benchmark eval``
  of a saved policy, whose method name is not registered, or a task or method removed).

Records are rewritten atomically, and only to add a fingerprint or an ``equivalent_code``
entry; nothing else in them changes. ``dry_run`` computes the verdicts and writes nothing. Run
it when no sweep is writing into the same directory (a sweep renames stale records aside).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Callable

from resbench.cell import resolve_cell, spec_identity
from resbench.provenance import code_difference, code_identity, same_code
from resbench.results import fingerprint as fp
from resbench.results.records import (is_current_code, iter_records, now_utc, spec_difference,
                                      write_json_atomic)

VERDICTS = ("current", "sealed", "checked", "stale", "unchecked", "unreplayable")
"""What ``check_records`` says of a record (module docstring)."""
GOOD = ("current", "sealed", "checked")
"""Verdicts under which a record stands for today's code."""


@dataclasses.dataclass(frozen=True)
class Verdict:
    """What ``check_records`` found for one record."""

    path: Path
    """The record's file."""
    verdict: str
    """One of ``VERDICTS``."""
    detail: str
    """One line: why."""


def check_record(path: Path, rec: dict, code: dict, dry_run: bool = False) -> Verdict:
    """The verdict on one valid ok record (module docstring); rewrites it unless ``dry_run``."""
    request = fp.request_of(rec)
    try:
        rc = resolve_cell(request)
    except (KeyError, ValueError) as e:   # unknown task/method, bad config, CellError
        return Verdict(path, "unreplayable", f"its request does not resolve today: {e}")
    if spec_identity(rec["spec"]) != rc.spec_id:
        return Verdict(path, "stale", "its request resolves to another spec today: "
                                      + spec_difference(rec["spec"], rc.spec))
    own = same_code(rec["code"], code)
    stored = rec.get("fingerprint")
    if is_current_code(rec, code) and (stored is not None or not own):
        return Verdict(path, "current", "made by today's code" if own else
                       "checked equivalent to today's code before")
    if stored is None and not own:
        return Verdict(path, "unchecked",
                       f"made by other code ({code_difference(rec['code'], code)}) and carries "
                       f"no fingerprint to replay: rerun it")
    try:
        now = fp.compute(request)
    except fp.FingerprintError as e:
        return Verdict(path, "unreplayable", str(e))
    if own:                                             # a current record without one: seal it
        if not dry_run:
            write_json_atomic(path, {**rec, "fingerprint": now})
        return Verdict(path, "sealed", f"fingerprint {now['digest']} stored")
    moved = fp.differing_parts(stored, now)
    if moved:
        return Verdict(path, "stale", f"its fingerprint differs on today's code in "
                                      f"{', '.join(moved)} ({stored['digest']} -> "
                                      f"{now['digest']}): rerun it")
    if not dry_run:
        entries = [*(rec.get("equivalent_code") or []), fp.equivalent_entry(now, now_utc())]
        write_json_atomic(path, {**rec, "equivalent_code": entries})
    return Verdict(path, "checked", f"fingerprint {now['digest']} replayed the same on today's "
                                    f"code ({code['source_hash']})")


def check_records(root: Path | str, dry_run: bool = False,
                  report: Callable[[Verdict], None] | None = None) -> list[Verdict]:
    """``check_record`` on every valid ok record under ``root``, in path order."""
    code = code_identity()
    out = []
    for path, rec in iter_records(root):
        v = check_record(path, rec, code, dry_run)
        out.append(v)
        if report is not None:
            report(v)
    return out
