"""Checking a submission file: ``validate_file(path) -> (Submission | None, problems)``.

A submission comes from anyone, so it is read as hostile data, in this order, each step refusing
with a ``(json_path, message)`` problem instead of raising:

1. the file: a regular file of at most ``MAX_SUBMISSION_BYTES``, UTF-8 text;
2. the JSON: well formed, no duplicate keys (``object_pairs_hook``), no ``NaN``/``Infinity``
   tokens (``parse_constant``), no number that overflows to infinity or integer longer than
   ``MAX_INT_DIGITS`` digits, nesting at most ``MAX_DEPTH`` deep (counted on the text before
   parsing, so a deep document never reaches a recursive parser or pydantic), no string that is
   not valid Unicode;
3. the models (``resbench.leaderboard.schema``): every pydantic error with its JSON path, e.g.
   ``seeds[2].episodes[4].success``, and the consistency checks;
4. the seeds' policies (only for a schema-valid submission): the policy class is a key of
   ``POLICY_LOADERS``; seed ``s``'s files are in ``seed-<s>/`` beside the submission, a real
   folder (not a symlink) holding exactly the listed files, each a regular file (not a symlink)
   of the stated size and SHA-256 (a residual-PPO policy's BC prior in its one sub-folder
   ``prior/``: a real folder holding exactly ``policy.json`` and ``policy.safetensors``; no other
   artifact has a folder); ``.safetensors`` files have a well-formed header
   whose tensors tile the file (``architecture.read_header``: only the header is read — no tensor
   is loaded, nothing is unpickled or imported); ``.json`` files are JSON objects read as in
   step 2; ``policy.json`` names the same class, the seed it is filed under and, where it says,
   the same task and spec hash; no two seeds share one weight file;
5. the architecture: the tensor shapes of ``policy.safetensors`` are exactly the network that
   ``policy.json`` describes (for a residual-PPO policy, also those of
   ``prior/policy.safetensors`` the prior ``prior/policy.json`` describes), within the schema's
   parameter cap (``architecture.check_architecture``) — so a loader never allocates more than
   the weights hold.

At most ``MAX_PROBLEMS`` problems are listed (then one saying how many more there were).
``validate_file`` never writes anything.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import stat
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import ValidationError

from resbench.leaderboard.problems import error_problems, json_path, safe_text
from resbench.leaderboard.schema import (POLICY_SIDECAR, POLICY_WEIGHTS, PRIOR_DIR, PRIOR_FILES,
                                         Submission, seed_folder)

MAX_SUBMISSION_BYTES = 20 * 2 ** 20
"""Largest submission file (20 MiB: 100 seeds × 1,000 episodes fit comfortably)."""
MAX_SIDECAR_BYTES = 5 * 2 ** 20
"""Largest JSON file of an artifact."""
MAX_DEPTH = 24
"""Deepest nesting of arrays/objects in a submission (a valid one needs about 8)."""
MAX_INT_DIGITS = 20
"""Longest integer literal (2⁶³ has 19 digits)."""
MAX_PROBLEMS = 200
"""Problems listed per file; the rest are counted."""

Problem = tuple[str, str]
"""``(json_path, message)``; ``$`` is the document (or the file) itself."""


class JsonRefused(ValueError):
    """JSON text that is refused (duplicate key, non-finite or oversized number, too deep)."""


# A JSON string literal, unrolled (linear time, no backtracking blow-up).
_STRING_RE = re.compile(r'"[^"\\]*(?:\\.[^"\\]*)*"', re.S)
_OPEN = np.frombuffer(b"[{", dtype=np.uint8)
_CLOSE = np.frombuffer(b"]}", dtype=np.uint8)


def nesting_depth(text: str) -> int:
    """Deepest bracket nesting of JSON ``text``, strings ignored (an upper bound for invalid
    text). Vectorised: string literals are blanked, then depth = max cumulative sum of +1 per
    ``[``/``{`` and −1 per ``]``/``}``."""
    raw = np.frombuffer(_STRING_RE.sub('""', text).encode("utf-8", "surrogatepass"),
                        dtype=np.uint8)
    if raw.size == 0:
        return 0
    step = np.isin(raw, _OPEN).astype(np.int32) - np.isin(raw, _CLOSE).astype(np.int32)
    return int(max(np.cumsum(step).max(), 0))


def _pairs(pairs: list[tuple[str, Any]]) -> dict:
    out: dict = {}
    for k, v in pairs:
        if k in out:
            raise JsonRefused(f"duplicate key {safe_text(json.dumps(k), 80)} in an object "
                              f"(JSON keys must be unique)")
        out[k] = v
    return out


def _constant(token: str) -> Any:
    raise JsonRefused(f"{token} is not a JSON number; scores and returns must be finite")


def _float(text: str) -> float:
    x = float(text)
    if x in (float("inf"), float("-inf")):
        raise JsonRefused(f"number {safe_text(text, 40)} overflows to infinity")
    return x


def _int(text: str) -> int:
    if len(text.lstrip("-")) > MAX_INT_DIGITS:
        raise JsonRefused(f"integer literal of {len(text)} digits: at most {MAX_INT_DIGITS}")
    return int(text)


def _check_strings(obj: Any) -> list[Problem]:
    """Problems for keys or strings that are not valid Unicode (lone surrogates from ``\\ud800``
    escapes), which could not be printed or written later."""
    stack: list[tuple[Any, tuple]] = [(obj, ())]
    while stack:
        x, loc = stack.pop()
        if isinstance(x, str):
            try:
                x.encode("utf-8")
            except UnicodeEncodeError:
                return [(json_path(loc), "string is not valid Unicode (lone surrogate escape)")]
        elif isinstance(x, dict):
            for k, v in x.items():
                try:
                    k.encode("utf-8")
                except UnicodeEncodeError:
                    return [(json_path(loc), "a key is not valid Unicode (lone surrogate "
                                             "escape)")]
                stack.append((v, loc + (k,)))
        elif isinstance(x, list):
            stack.extend((v, loc + (i,)) for i, v in enumerate(x))
    return []


def parse_json_text(text: str, max_depth: int = MAX_DEPTH) -> tuple[Any, list[Problem]]:
    """``(value, [])`` for acceptable JSON ``text``, else ``(None, problems)`` (steps 2 of the
    module docstring)."""
    depth = nesting_depth(text)
    if depth > max_depth:
        return None, [("$", f"JSON nested {depth} deep; at most {max_depth} levels are read")]
    try:
        obj = json.loads(text, object_pairs_hook=_pairs, parse_constant=_constant,
                         parse_float=_float, parse_int=_int)
    except JsonRefused as e:
        return None, [("$", str(e))]
    except json.JSONDecodeError as e:
        return None, [("$", f"invalid JSON at line {e.lineno} column {e.colno}: {e.msg}")]
    except (ValueError, RecursionError) as e:
        return None, [("$", f"invalid JSON: {safe_text(str(e), 120)}")]
    return obj, _check_strings(obj)


def read_json_file(path: Path | str, max_bytes: int,
                   max_depth: int = MAX_DEPTH) -> tuple[Any, list[Problem]]:
    """Read ``path`` (a regular file of at most ``max_bytes``, UTF-8) and parse it as
    ``parse_json_text`` does: ``(value, [])`` or ``(None, problems)``."""
    path = Path(path)
    try:
        st = os.stat(path)
    except FileNotFoundError:
        return None, [("$", f"no such file {safe_text(str(path))}")]
    except OSError as e:
        return None, [("$", f"cannot read {safe_text(str(path))}: {e.strerror}")]
    if not stat.S_ISREG(st.st_mode):
        return None, [("$", f"{safe_text(str(path))} is not a regular file")]
    if st.st_size > max_bytes:
        return None, [("$", f"file of {st.st_size} bytes; at most {max_bytes} are read")]
    try:
        with open(path, "rb") as f:
            raw = f.read(st.st_size + 1)      # not max_bytes: read(n) reserves n bytes first
    except OSError as e:
        return None, [("$", f"cannot read {safe_text(str(path))}: {e.strerror}")]
    if len(raw) > max_bytes:
        return None, [("$", f"file larger than {max_bytes} bytes")]
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as e:
        return None, [("$", f"not UTF-8 text (byte {e.start}: {e.reason})")]
    return parse_json_text(text, max_depth)


def _cap(problems: list[Problem]) -> list[Problem]:
    if len(problems) <= MAX_PROBLEMS + 1:
        return problems
    rest = len(problems) - MAX_PROBLEMS
    return problems[:MAX_PROBLEMS] + [("$", f"{rest} more problems not listed")]


def validate_file(path: Path | str) -> tuple[Submission | None, list[Problem]]:
    """Check the submission at ``path`` and its artifact files (module docstring).

    Returns ``(submission, [])`` when it is valid, else ``(None, problems)`` with every problem
    found (at most ``MAX_PROBLEMS``), each ``(json_path, message)``.
    """
    path = Path(path)
    obj, problems = read_json_file(path, MAX_SUBMISSION_BYTES)
    if problems:
        return None, problems
    try:
        sub = Submission.model_validate(obj)
    except ValidationError as e:
        return None, _cap(error_problems(e, limit=MAX_PROBLEMS))
    problems = artifact_problems(sub, path.parent)
    return (None, _cap(problems)) if problems else (sub, [])


def sha256_of(fd: int) -> str:
    """SHA-256 (hex) of everything readable from an open file descriptor."""
    h = hashlib.sha256()
    while chunk := os.read(fd, 1 << 20):
        h.update(chunk)
    return h.hexdigest()


def _open_plain(path: Path) -> int:
    """An fd of ``path`` opened without following a symlink; ``OSError`` if not a regular
    file."""
    fd = os.open(path, os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0))
    if not stat.S_ISREG(os.fstat(fd).st_mode):
        os.close(fd)
        raise OSError(f"{path.name} is not a regular file")
    return fd


def safetensors_problem(path: Path) -> str | None:
    """Why ``path`` is not a safetensors file holding at least one tensor, or ``None``.
    Only the header is parsed (``architecture.read_header``); no tensor is loaded, nothing is
    unpickled."""
    from resbench.leaderboard.architecture import ArchitectureError, read_header
    try:
        read_header(path)
    except ArchitectureError as e:
        return str(e).removeprefix(f"{path.name}: ")
    return None


def artifact_problems(sub: Submission, folder: Path | str) -> list[Problem]:
    """Problems of the seeds' policies in ``folder`` (steps 4–5 of the module docstring): each
    seed's files in ``folder/seed-<seed>/``, a real folder holding exactly those files; no two
    seeds with the same weights (one policy claimed as several seeds' runs)."""
    from resbench.baselines.methods import POLICY_LOADERS
    out: list[Problem] = []
    folder = Path(folder)
    weights: dict[str, int] = {}
    for i, s in enumerate(sub.seeds):
        art = s.artifact
        if art is None:
            continue
        where = f"seeds[{i}].artifact"
        if art.policy_class not in POLICY_LOADERS:
            out.append((f"{where}.policy_class", f"{art.policy_class!r} is not a registered "
                        f"policy class; known: {', '.join(sorted(POLICY_LOADERS))}"))
            continue
        problems = _seed_folder_problems(sub, s, folder, where)
        out.extend(problems)
        if problems:
            continue
        digest = next(f.sha256 for f in art.files if f.name == POLICY_WEIGHTS)
        if digest in weights:
            out.append((f"{where}.files", f"seed {s.seed}'s weights are seed {weights[digest]}'s "
                        f"(the same file): each seed's claim is its own run's policy"))
        weights.setdefault(digest, s.seed)
    return out


def _seed_folder_problems(sub: Submission, s, folder: Path, where: str) -> list[Problem]:
    art = s.artifact
    name = seed_folder(s.seed)
    d = folder / name
    try:
        st = os.lstat(d)
    except FileNotFoundError:
        return [(where, f"no folder {name}/ beside the submission (in {safe_text(str(folder))})"
                 f" holding seed {s.seed}'s policy")]
    except OSError as e:
        return [(where, f"cannot read {name}/: {e.strerror}")]
    if stat.S_ISLNK(st.st_mode) or not stat.S_ISDIR(st.st_mode) \
            or d.resolve().parent != folder.resolve():
        return [(where, f"{name} is a symbolic link or not a folder; a seed's policy files are "
                        f"plain files in a plain folder beside the submission")]
    listed = {f.name for f in art.files}
    # the schema allows one sub-folder (a residual-PPO policy's prior/) and only its two files
    top = {n.split("/", 1)[0] for n in listed}
    problem = _listing_problem(d, name, top)
    if problem:
        return [(where, problem)]
    if PRIOR_DIR in top:
        p = d / PRIOR_DIR
        try:
            pst = os.lstat(p)
        except OSError as e:
            return [(where, f"cannot read {name}/{PRIOR_DIR}/: {e.strerror}")]
        if stat.S_ISLNK(pst.st_mode) or not stat.S_ISDIR(pst.st_mode) \
                or p.resolve().parent != d.resolve():
            return [(where, f"{name}/{PRIOR_DIR} is a symbolic link or not a folder; a policy's "
                            f"prior is plain files in a plain folder")]
        problem = _listing_problem(p, f"{name}/{PRIOR_DIR}",
                                   {n.split("/", 1)[1] for n in listed if n in PRIOR_FILES})
        if problem:
            return [(where, problem)]
    out: list[Problem] = []
    for j, f in enumerate(art.files):
        out.extend(_file_problems(sub, s, d, f, f"{where}.files[{j}]"))
    if not out:
        out.extend(architecture_problems(art.policy_class, d, where,
                                         {f.name: f.sha256 for f in art.files}))
    return out


def _listing_problem(d: Path, name: str, listed: set[str]) -> str | None:
    """Why the folder ``d`` (shown as ``name``) does not hold exactly ``listed``, or ``None``."""
    try:
        present = set(os.listdir(d))
    except OSError as e:
        return f"cannot list {name}/: {e.strerror}"
    if present == listed:
        return None
    extra, missing = sorted(present - listed), sorted(listed - present)
    what = "; ".join(x for x in (
        f"unlisted {', '.join(safe_text(n, 40) for n in extra[:3])}" if extra else "",
        f"missing {', '.join(missing[:3])}" if missing else "") if x)
    return f"{name}/ must hold exactly the files listed ({what})"


def _file_problems(sub: Submission, s, d: Path, f, where: str) -> list[Problem]:
    p = d / f.name
    try:
        st = os.lstat(p)
    except OSError as e:
        return [(f"{where}.name", f"cannot read {f.name}: {e.strerror}")]
    if stat.S_ISLNK(st.st_mode) or not stat.S_ISREG(st.st_mode):
        return [(f"{where}.name", f"{f.name} is a symbolic link or not a regular file; "
                 f"artifact files are plain files")]
    if st.st_size != f.bytes:
        return [(f"{where}.bytes", f"{f.name} has {st.st_size} bytes, {f.bytes} stated")]
    try:
        fd = _open_plain(p)
    except OSError as e:
        return [(f"{where}.name", f"cannot open {f.name}: {safe_text(str(e), 120)}")]
    try:
        digest = sha256_of(fd)
    finally:
        os.close(fd)
    if digest != f.sha256:
        return [(f"{where}.sha256", f"{f.name} has SHA-256 {digest}, not the stated one")]
    if f.name.endswith(".safetensors"):
        why = safetensors_problem(p)
        return [(f"{where}.name", f"{f.name}: {why}")] if why else []
    return _sidecar_problems(sub, s, p, where, f.name)


def architecture_problems(policy_class: str, folder: Path, where: str,
                          digests: dict[str, str] | None = None) -> list[Problem]:
    """Step 5 of the module docstring for the checked files in ``folder`` (a residual-PPO
    policy's with its ``prior/``; ``digests``: the files' SHA-256, checked against the
    ``tensors_sha256`` its loaders check): ``[]`` or one problem naming what differs."""
    from resbench.leaderboard.architecture import (ArchitectureError, check_architecture,
                                                   read_header)
    from resbench.leaderboard.schema import PRIOR_CLASSES
    meta, problems = read_json_file(folder / POLICY_SIDECAR, MAX_SIDECAR_BYTES)
    if problems or not isinstance(meta, dict):
        return [(where, f"{POLICY_SIDECAR}: unreadable")]
    prior = None
    try:
        if policy_class in PRIOR_CLASSES:
            pmeta, problems = read_json_file(folder / PRIOR_FILES[0], MAX_SIDECAR_BYTES)
            if problems or not isinstance(pmeta, dict):
                return [(where, f"{PRIOR_FILES[0]}: unreadable")]
            prior = (pmeta, read_header(folder / PRIOR_FILES[1]))
        check_architecture(policy_class, meta, read_header(folder / POLICY_WEIGHTS), prior,
                           digests)
    except ArchitectureError as e:
        return [(where, str(e))]
    return []


def accepted_policy_specs(sub: Submission) -> set[str]:
    """Spec hashes a policy artifact of ``sub`` may come from: the records' own (a learner's
    run) or, for records of ``benchmark eval``, the spec the evaluated policy was trained under
    (``spec.method.config.policy.trained.spec_hash``)."""
    out = {sub.task.spec_hash}
    policy = sub.spec.method.config.get("policy")
    trained = policy.get("trained") if isinstance(policy, dict) else None
    if isinstance(trained, dict) and isinstance(trained.get("spec_hash"), str):
        out.add(trained["spec_hash"])
    return out


def _sidecar_problems(sub: Submission, s, path: Path, where: str,
                      name: str) -> list[Problem]:
    """Problems of the artifact's JSON file ``name`` at ``path`` (its ``policy.json``: the
    class, seed, task and spec it names; a prior's ``policy.json`` is checked in step 5)."""
    obj, problems = read_json_file(path, MAX_SIDECAR_BYTES)
    if problems:
        return [(f"{where}.name", f"{name}: {m}") for _, m in problems]
    if not isinstance(obj, dict):
        return [(f"{where}.name", f"{name} must hold a JSON object")]
    if name != POLICY_SIDECAR:
        return []
    out = []
    art = s.artifact
    if obj.get("policy_class") != art.policy_class:
        out.append((f"{where}.name", f"policy.json names policy class "
                    f"{safe_text(repr(obj.get('policy_class')), 60)}, the artifact's "
                    f"policy_class is {art.policy_class!r}"))
    if "task" in obj and obj["task"] != sub.task.id:
        out.append((f"{where}.name", f"policy.json was trained on task "
                    f"{safe_text(repr(obj['task']), 60)}, the submission is of {sub.task.id}"))
    if obj.get("seed") != s.seed:
        out.append((f"{where}.name", f"policy.json is the policy of seed "
                    f"{safe_text(repr(obj.get('seed')), 30)}, filed as seed {s.seed}'s"))
    allowed = accepted_policy_specs(sub)
    if "spec_hash" in obj and obj["spec_hash"] not in allowed:
        out.append((f"{where}.name", f"policy.json comes from spec "
                    f"{safe_text(repr(obj['spec_hash']), 40)}, not from this submission's records "
                    f"({' or '.join(sorted(allowed))})"))
    return out
