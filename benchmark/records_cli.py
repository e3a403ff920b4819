"""``benchmark records check DIR``: the command over ``resbench.results.check``."""

from __future__ import annotations

import argparse
import collections
import sys
from pathlib import Path

EXIT_ALL_CURRENT, EXIT_NOT_ALL_CURRENT = 0, 1
"""``records check`` exits 0 when every record stands for today's code, 1 when some do not
(a script can gate on it); bad input is the CLI's usual 2."""


def cmd_records_check(args: argparse.Namespace) -> int:
    from resbench.args import UsageError
    from resbench.results.check import GOOD, VERDICTS, check_records
    root = Path(args.dir)
    if not root.is_dir():
        raise UsageError(f"{root} is not a directory of records (give the --out of a run, "
                         f"sweep or study)")

    def report(v) -> None:
        if args.verbose or v.verdict not in ("current",):
            print(f"{v.verdict:<12} {v.path.relative_to(root)}: {v.detail}", flush=True)

    verdicts = check_records(root, dry_run=args.dry_run, report=report)
    counts = collections.Counter(v.verdict for v in verdicts)
    print(f"{len(verdicts)} records: " + ", ".join(f"{counts[k]} {k}" for k in VERDICTS
                                                  if counts[k]) +
          (" (dry run: nothing written)" if args.dry_run else ""), file=sys.stderr)
    return EXIT_ALL_CURRENT if all(v.verdict in GOOD for v in verdicts) else EXIT_NOT_ALL_CURRENT


def add_records_parser(sub) -> None:
    """``benchmark records check`` on the CLI's subparsers."""
    s = sub.add_parser("records", help="check which records still stand for today's code")
    rs = s.add_subparsers(dest="records_command", required=True, parser_class=type(s))
    c = rs.add_parser(
        "check", help="seal current records with a fingerprint; replay the fingerprints of "
                      "records made by other code and mark them current when nothing moved")
    c.add_argument("dir", help="a results directory (its records are found recursively)")
    c.add_argument("--dry-run", action="store_true", help="compute the verdicts, write nothing")
    c.add_argument("-v", "--verbose", action="store_true",
                   help="also list the records that were current already")
    c.set_defaults(func=cmd_records_check)
