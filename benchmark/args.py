"""Parsing of what users type, shared by ``benchmark run``, ``eval``, ``sweep`` and sweep files.

One spelling each everywhere: ``--seeds 0 1 2`` or ``--seeds 0-4`` (or ``0,1,2``, ``0-2 7``);
``--set SECTION.FIELD=VALUE`` with SECTION ``task``, ``method`` or ``protocol`` and VALUE as JSON
(a bare word is a string); ``--out`` defaults to ``runs``. Every error is a ``UsageError`` whose
message is one line naming the flag or key, the value, and what is allowed.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import NoReturn

from resbench.cell import OVERRIDE_SECTIONS
from resbench.protocol import ROOT_SEED_LIMIT

DEFAULT_OUT = "runs"
"""Default results directory of ``run``, ``eval``, ``sweep`` and ``table``."""
EXIT_USAGE = 2


class UsageError(ValueError):
    """Bad command-line or sweep-file input; the message is one line."""


class OneLineParser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose errors are one line (``prog: error: ...``) and exit 2."""

    def error(self, message: str) -> NoReturn:
        line = " ".join(message.split())
        self.exit(EXIT_USAGE, f"{self.prog}: error: {line} (see {self.prog} --help)\n")


def parse_seeds(tokens: list[str] | str | list[int], where: str = "--seeds") -> list[int]:
    """Seeds from ``["0", "1", "2"]``, ``["0-4"]``, ``"0,1,2"``, ``"0-2,7"`` or a list of ints.

    Ranges are inclusive; seeds are integers in [0, 2³²), each at most once.
    """
    if isinstance(tokens, str):
        tokens = [tokens]
    if not isinstance(tokens, (list, tuple)) or not tokens:
        raise UsageError(f"{where}: expected seeds like 0 1 2 or 0-4, got {tokens!r}")
    seeds: list[int] = []
    for tok in tokens:
        if isinstance(tok, bool):
            raise UsageError(f"{where}: {tok!r} is not a seed; seeds are integers like 0 1 2")
        if isinstance(tok, int):
            seeds.append(tok)
            continue
        if not isinstance(tok, str):
            raise UsageError(f"{where}: {tok!r} is not a seed; seeds are integers like 0 1 2")
        for part in tok.replace(",", " ").split():
            lo, dash, hi = part.partition("-")
            try:
                if dash:
                    a, b = int(lo), int(hi)
                    if b < a:
                        raise UsageError(f"{where}: range {part!r} runs backwards; write "
                                         f"{b}-{a}")
                    if b - a >= 10_000:
                        raise UsageError(f"{where}: range {part!r} has more than 10000 seeds")
                    seeds.extend(range(a, b + 1))
                else:
                    seeds.append(int(part))
            except ValueError as e:
                if isinstance(e, UsageError):
                    raise
                raise UsageError(f"{where}: {part!r} is not a seed; use integers like 0 1 2 or "
                                 f"an inclusive range like 0-4") from None
    for s in seeds:
        if not 0 <= s < ROOT_SEED_LIMIT:
            raise UsageError(f"{where}: seed {s} is out of range; seeds are integers in "
                             f"[0, {ROOT_SEED_LIMIT})")
    dup = sorted({s for s in seeds if seeds.count(s) > 1})
    if dup:
        raise UsageError(f"{where}: seed(s) {dup} given more than once")
    if not seeds:
        raise UsageError(f"{where}: no seeds given")
    return seeds


def parse_set(items: list[str] | None) -> dict:
    """``["task.clearance=0.003", "method.demos.n=10"]`` → nested override dict (JSON values)."""
    out: dict = {}
    for item in items or []:
        key, sep, raw = item.partition("=")
        parts = key.strip().split(".")
        if not sep or len(parts) < 2 or parts[0] not in OVERRIDE_SECTIONS or not all(parts):
            raise UsageError(
                f"--set {item!r}: expected SECTION.FIELD=VALUE with SECTION one of "
                f"{', '.join(OVERRIDE_SECTIONS)} (e.g. task.clearance=0.003, method.demos.n=10)")
        try:
            value = json.loads(raw)
        except json.JSONDecodeError:
            value = raw  # a bare string
        if isinstance(value, float) and value != value or value in (float("inf"), float("-inf")):
            raise UsageError(f"--set {item!r}: {raw} is not a finite number")
        d = out
        for p in parts[:-1]:
            nxt = d.setdefault(p, {})
            if not isinstance(nxt, dict):
                raise UsageError(f"--set {item!r}: {'.'.join(parts[:-1])} was already set to a "
                                 f"value, it cannot also have fields")
            d = nxt
        if parts[-1] in d:
            raise UsageError(f"--set {item!r}: {key} is given twice")
        d[parts[-1]] = value
    return out


def _int_at_least(low: int):
    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
        if v < low:
            raise argparse.ArgumentTypeError(f"{v} must be >= {low}")
        return v
    parse.__name__ = f"integer >= {low}"
    return parse


positive_int = _int_at_least(1)
"""argparse type: an integer >= 1."""
non_negative_int = _int_at_least(0)
"""argparse type: an integer >= 0."""


def positive_float(text: str) -> float:
    """argparse type: a finite number > 0."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not v > 0 or v == float("inf"):
        raise argparse.ArgumentTypeError(f"{text} must be a finite number > 0")
    return v


def say(msg: str) -> None:
    """A progress or status line on stderr."""
    print(msg, file=sys.stderr, flush=True)
