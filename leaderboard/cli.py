"""Command-line parsers of the leaderboard, added to ``benchmark`` by ``add_leaderboard_parsers``.

- ``benchmark submit RUNS_DIR --method-name NAME [--description TEXT] [--link URL ...]
  [--policies] --out submission.json``: with ``--policies`` every seed's saved policy (each
  record's ``extra.checkpoint``) goes into ``seed-<s>/`` beside the submission
- ``benchmark leaderboard validate FILE``: exit 0 when valid, else 2 with every problem on its own
  line ``FILE: JSON_PATH: message`` (on stderr)
- ``benchmark leaderboard build SUBMISSIONS_DIR --out site/ [--verifications FILE] [--seed N]``
- ``benchmark leaderboard verify ...``: added when ``verify_cmd`` is given (written elsewhere)

Each sub-command sets ``func(args) -> int``. ``submit`` and ``build`` raise ``UsageError``
subclasses (``SubmissionError``, ``BoardError``, ``VerificationError``) for bad input, which the
main CLI turns into exit 2 with one line; ``validate`` reports problems itself (it lists them
all) and never raises for a bad file.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Callable

from resbench.args import EXIT_USAGE, OneLineParser, non_negative_int, say

EXIT_OK = 0


def cmd_submit(args) -> int:
    from resbench.leaderboard.submit import (SubmissionError, build_submission,
                                             policies_of_records, write_submission)
    from resbench.results.tables import load_cells
    root = Path(args.runs_dir)
    if not root.is_dir():
        raise SubmissionError(f"no results directory {root}: pass the --out directory of "
                              f"`benchmark run` for one task, method and engine")
    records, skipped = load_cells(root)
    if skipped:
        s = skipped[0]
        more = f" (and {len(skipped) - 1} more)" if len(skipped) > 1 else ""
        raise SubmissionError(f"{s.path}: {s.reason}{more}; a submission takes only the ok "
                              f"records of one configuration: rerun or move the others away")
    if args.artifact:
        say("--artifact is deprecated: a submission carries every seed's policy, each taken "
            "from its record (what --policies does); the value given is not used")
    policies = policies_of_records(records) if args.policies or args.artifact else None
    sub = build_submission(records, args.method_name, args.description or "", args.link or [],
                           policies=policies)
    out = write_submission(sub, args.out, policies=policies)
    say(f"submission of {sub.task.id} / {sub.spec.method.name} / {sub.backend.name}: "
        f"{len(sub.seeds)} seeds × {sub.protocol.eval_episodes} episodes"
        + (f", every seed's {sub.policy_class} policy" if sub.has_policies else
           ", no policies (claims only: it cannot be verified)"))
    print(out)
    return EXIT_OK


def cmd_validate(args) -> int:
    from resbench.leaderboard.problems import safe_text
    from resbench.leaderboard.validate import validate_file
    sub, problems = validate_file(args.file)
    name = safe_text(str(args.file), 200)
    if sub is None:
        for path, msg in problems:
            print(f"{name}: {path}: {msg}", file=sys.stderr)
        print(f"{name}: invalid ({len(problems)} problem{'s' * (len(problems) != 1)})",
              file=sys.stderr)
        return EXIT_USAGE
    print(f"{name}: valid submission of {sub.task.id} / {safe_text(sub.method.name, 80)} / "
          f"{sub.backend.name}: {len(sub.seeds)} seeds"
          + (f", every seed's {sub.policy_class} policy" if sub.has_policies else
             ", no policies"))
    return EXIT_OK


def cmd_build(args) -> int:
    from resbench.leaderboard.board import build_board
    out = build_board(args.submissions_dir, args.out, verifications=args.verifications,
                      seed=args.seed)
    board = json.loads((out / "board.json").read_text(encoding="utf-8"))
    for s in board["skipped"]:
        say(f"skipped {s['file']}: {s['reason']}")
    say(f"{len(board['rows'])} submissions on the board, {len(board['skipped'])} skipped")
    print(out / "index.html")
    return EXIT_OK


def add_leaderboard_parsers(subparsers, verify_cmd: Callable[[argparse.ArgumentParser], None]
                            | None = None) -> None:
    """Add ``submit`` and ``leaderboard {validate,build[,verify]}`` to ``subparsers`` (the
    ``add_subparsers()`` of the ``benchmark`` parser).

    ``verify_cmd``: when given, ``leaderboard verify`` is added and ``verify_cmd(parser)`` is
    called with its sub-parser to add its arguments and ``set_defaults(func=...)``.
    """
    s = subparsers.add_parser("submit", help="a leaderboard submission (JSON) from the records "
                                             "of one configuration")
    s.add_argument("runs_dir", metavar="RUNS_DIR",
                   help="records of one task, method and engine (e.g. runs/<task>/<method>/"
                        "<engine>), at least 3 seeds")
    s.add_argument("--method-name", required=True, metavar="NAME",
                   help="name shown on the board (any text, at most 80 characters)")
    s.add_argument("--description", metavar="TEXT", help="what the method is (<= 1000 chars)")
    s.add_argument("--link", action="append", metavar="URL",
                   help="http(s) link (paper, code); repeatable, at most 10")
    s.add_argument("--policies", action="store_true",
                   help="include every seed's saved policy (each record's extra.checkpoint), so "
                        "`leaderboard verify` can re-measure each seed")
    s.add_argument("--artifact", metavar="IGNORED", help=argparse.SUPPRESS)
    s.add_argument("--out", required=True, metavar="submission.json",
                   help="where to write the submission (artifact files go beside it)")
    s.set_defaults(func=cmd_submit)

    lb = subparsers.add_parser("leaderboard", help="validate submissions, build the static board")
    lsub = lb.add_subparsers(dest="leaderboard_command", required=True,
                             parser_class=OneLineParser)
    v = lsub.add_parser("validate", help="check a submission file and its artifact; exit 2 "
                                         "listing every problem with its JSON path")
    v.add_argument("file", metavar="FILE")
    v.set_defaults(func=cmd_validate)

    b = lsub.add_parser("build", help="write the static board (index.html, board.json, curves)")
    b.add_argument("submissions_dir", metavar="SUBMISSIONS_DIR")
    b.add_argument("--out", required=True, metavar="SITE_DIR",
                   help="output folder (replaced as a whole if it holds a board)")
    b.add_argument("--verifications", metavar="FILE",
                   help="verification results of `leaderboard verify` (JSON)")
    b.add_argument("--seed", type=non_negative_int, default=0,
                   help="root seed of the bootstrap (default 0)")
    b.set_defaults(func=cmd_build)

    if verify_cmd is not None:
        if not callable(verify_cmd):
            raise TypeError(f"verify_cmd must be callable(parser), got {type(verify_cmd).__name__}")
        verify_cmd(lsub.add_parser("verify", help="re-evaluate a submission's policy on hidden "
                                                  "seeds"))
