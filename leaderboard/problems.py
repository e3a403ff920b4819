"""Problems as ``(json_path, message)``: pydantic errors mapped to JSON paths, printable text.

``json_path(("seeds", 2, "episodes", 4, "success"))`` is ``seeds[2].episodes[4].success``; the
document itself is ``$``. Messages pass through ``safe_text`` so that whatever a hostile file
holds (control characters, lone surrogates, megabyte strings) prints as one short line.
"""

from __future__ import annotations

import json

from pydantic import ValidationError

def json_path(loc: tuple | list) -> str:
    """``("seeds", 2, "episodes", 4, "success")`` → ``seeds[2].episodes[4].success``; keys that
    are not identifiers are quoted (``versions["a b"]``); the root is ``$``."""
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        elif isinstance(part, str) and part.isidentifier() and part.isascii():
            out += f".{part}" if out else part
        else:
            out += f"[{safe_text(json.dumps(str(part)), 60)}]"
    return out or "$"


def safe_text(s: str, limit: int = 300) -> str:
    """``s`` shortened to ``limit`` characters, control characters and lone surrogates escaped,
    so it prints on any terminal."""
    s = s.encode("utf-8", "backslashreplace").decode("utf-8")
    s = "".join(c if c.isprintable() else ascii(c)[1:-1] for c in s)
    return s if len(s) <= limit else s[:limit - 1] + "…"


def error_problems(exc: ValidationError, limit: int | None = None) -> list[tuple[str, str]]:
    """``(json_path, message)`` of each error of ``exc``; a consistency error is expanded into
    its problems, each with its own path. With ``limit``, at most that many, then one
    ``("$", "N more problems not listed")`` (a hostile file can hold a million errors)."""
    out: list[tuple[str, str]] = []
    errors = exc.errors(include_url=False)
    for n, err in enumerate(errors):
        if limit is not None and len(out) >= limit:
            rest = len(errors) - n
            out.append(("$", f"{rest} more problem{'s' * (rest != 1)} not listed"))
            break
        loc = tuple(p for p in err.get("loc", ()) if p != "[key]")
        base = json_path(loc)
        ctx = err.get("ctx") or {}
        if err.get("type") == "submission_inconsistent" and "problems" in ctx:
            for path, msg in ctx["problems"]:
                out.append((path if base == "$" else f"{base}.{path}", safe_text(msg)))
            continue
        msg = err.get("msg", "invalid")
        if "[key]" in err.get("loc", ()):
            msg = f"key: {msg}"
        inp = err.get("input")
        if isinstance(inp, str) and len(inp) > 60:
            inp = inp[:60]
        scalar = inp is None or isinstance(inp, (str, int, float, bool))
        if scalar and err.get("type") not in ("missing", "extra_forbidden"):
            msg += f" (got {safe_text(repr(inp), 60)})"
        out.append((base, safe_text(msg)))
    return out
