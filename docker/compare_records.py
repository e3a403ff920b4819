"""Compare two folders of result records episode by episode (docker/build_and_check.sh: the image's
records against the host's of the same cells).

Records are paired by their path under each folder (``TASK/METHOD/BACKEND/seedN-KEYHASH.json``,
the runner's layout; the key hash is the cell's, so a pair is the same cell by construction).
A pair agrees when both records ran (``status`` ok), have the same cell key and spec hash, and the
same episodes in the same order with equal ``seed``, ``success``, ``return``, ``length`` and
``metrics`` (same metric names; numbers equal within ``--atol``, 0 by default: bit for bit).
A record present on one side only is a difference. Code identity (``source_hash``, versions) is
reported beside each pair, not compared: the point is that the numbers do not depend on where
they were made.

    python docker/compare_records.py HOST_RUNS IMAGE_RUNS [--json OUT.json] [--atol 0]

Exit 0 when every pair agrees, 1 when anything differs, 2 when there is nothing to compare.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

EPISODE_FIELDS = ("seed", "success", "return", "length")


def find_records(root: Path) -> dict[str, Path]:
    """``relative path -> file`` of every record under ``root`` (the runner's scratch ``.work``
    folders and anything that is not a record left out)."""
    out = {}
    for p in sorted(root.rglob("*.json")):
        rel = p.relative_to(root)
        if any(part.startswith(".") for part in rel.parts):
            continue
        out[rel.as_posix()] = p
    return out


def _differs(a: object, b: object, atol: float) -> bool:
    if isinstance(a, bool) or isinstance(b, bool) or not isinstance(a, (int, float)) \
            or not isinstance(b, (int, float)):
        return a != b
    if math.isnan(a) and math.isnan(b):
        return False
    return not (a == b or abs(a - b) <= atol)


def compare_episodes(a: list[dict], b: list[dict], atol: float = 0.0) -> list[str]:
    """Every difference between two records' episode lists, one line each (empty: they agree)."""
    out = []
    if len(a) != len(b):
        out.append(f"{len(a)} episodes vs {len(b)}")
    for i, (ea, eb) in enumerate(zip(a, b)):
        for f in EPISODE_FIELDS:
            if _differs(ea.get(f), eb.get(f), atol):
                out.append(f"episode {i}: {f} {ea.get(f)!r} vs {eb.get(f)!r}")
        ma, mb = ea.get("metrics") or {}, eb.get("metrics") or {}
        if set(ma) != set(mb):
            out.append(f"episode {i}: metrics {sorted(ma)} vs {sorted(mb)}")
        for k in sorted(set(ma) & set(mb)):
            if _differs(ma[k], mb[k], atol):
                out.append(f"episode {i}: metrics.{k} {ma[k]!r} vs {mb[k]!r}")
    return out


def max_abs_diff(a: list[dict], b: list[dict]) -> float:
    """Largest |difference| of any episode number (return, metrics) between paired episodes."""
    worst = 0.0
    for ea, eb in zip(a, b):
        pairs = [(ea.get("return"), eb.get("return"))]
        ma, mb = ea.get("metrics") or {}, eb.get("metrics") or {}
        pairs += [(ma[k], mb[k]) for k in set(ma) & set(mb)]
        for x, y in pairs:
            if isinstance(x, (int, float)) and isinstance(y, (int, float)) \
                    and not isinstance(x, bool) and not isinstance(y, bool):
                d = abs(x - y)
                if not math.isnan(d):
                    worst = max(worst, d)
    return worst


def compare_records(a: dict, b: dict, atol: float = 0.0) -> list[str]:
    """Every difference between two records of one cell (empty: same outcomes)."""
    out = []
    for name, rec in (("first", a), ("second", b)):
        if rec.get("status") != "ok":
            out.append(f"{name} record's status is {rec.get('status')!r} "
                       f"(error: {rec.get('error')!r})")
    for key in ("key_hash",):
        if a.get("cell", {}).get(key) != b.get("cell", {}).get(key):
            out.append(f"cell.{key} {a.get('cell', {}).get(key)!r} vs "
                       f"{b.get('cell', {}).get(key)!r}")
    if a.get("spec_hash") != b.get("spec_hash"):
        out.append(f"spec_hash {a.get('spec_hash')!r} vs {b.get('spec_hash')!r}")
    out += compare_episodes(a.get("episodes") or [], b.get("episodes") or [], atol)
    return out


def compare_dirs(first: Path, second: Path, atol: float = 0.0) -> dict:
    """The comparison of two record folders, as a JSON-ready summary."""
    ra, rb = find_records(first), find_records(second)
    pairs = []
    for rel in sorted(set(ra) | set(rb)):
        if rel not in ra or rel not in rb:
            pairs.append({"record": rel, "agree": False,
                          "differences": [f"only under {first if rel in ra else second}"]})
            continue
        a, b = (json.loads(ra[rel].read_text()), json.loads(rb[rel].read_text()))
        diffs = compare_records(a, b, atol)
        ea, eb = a.get("episodes") or [], b.get("episodes") or []
        pairs.append({
            "record": rel, "agree": not diffs, "episodes": [len(ea), len(eb)],
            "successes": [sum(bool(e.get("success")) for e in ea),
                          sum(bool(e.get("success")) for e in eb)],
            "max_abs_diff": max_abs_diff(ea, eb),
            "source_hash": [a.get("code", {}).get("source_hash"),
                            b.get("code", {}).get("source_hash")],
            "python": [a.get("code", {}).get("versions", {}).get("python"),
                       b.get("code", {}).get("versions", {}).get("python")],
            "differences": diffs[:20] + ([f"... {len(diffs) - 20} more"] if len(diffs) > 20
                                         else []),
        })
    return {"first": str(first), "second": str(second), "atol": atol, "pairs": pairs,
            "agree": bool(pairs) and all(p["agree"] for p in pairs)}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("first", type=Path)
    p.add_argument("second", type=Path)
    p.add_argument("--atol", type=float, default=0.0,
                   help="absolute tolerance on numbers (default 0: equal bit for bit)")
    p.add_argument("--json", type=Path, help="also write the comparison here")
    args = p.parse_args(argv)
    result = compare_dirs(args.first, args.second, args.atol)
    if args.json:
        args.json.write_text(json.dumps(result, indent=1) + "\n")
    if not result["pairs"]:
        print(f"compare_records: no records under {args.first} or {args.second}", file=sys.stderr)
        return 2
    for pr in result["pairs"]:
        head = "agree" if pr["agree"] else "DIFFER"
        extra = ""
        if "episodes" in pr:
            extra = (f" ({pr['episodes'][0]} episodes, {pr['successes'][0]} vs "
                     f"{pr['successes'][1]} successes, max |diff| {pr['max_abs_diff']:.3g}; "
                     f"source_hash {pr['source_hash'][0]} vs {pr['source_hash'][1]}, "
                     f"python {pr['python'][0]} vs {pr['python'][1]})")
        print(f"{head}: {pr['record']}{extra}")
        for d in pr["differences"]:
            print(f"    {d}")
    print("records agree episode by episode" if result["agree"] else "records DIFFER")
    return 0 if result["agree"] else 1


if __name__ == "__main__":
    raise SystemExit(main())
