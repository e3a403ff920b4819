"""The static leaderboard: ``build_board(submissions_dir, out_dir) -> out_dir``.

Every ``*.json`` under SUBMISSIONS_DIR (not under hidden folders or the output folder, not a
symlink) is read with ``validate_file``; an invalid one is listed as skipped with the reason and
never stops the build (JSON files that a valid submission lists as its artifact files are not
submissions and are not listed). Per valid submission, from its per-seed success rates:

- **IQM** across seeds and its **95 % stratified-bootstrap percentile CI**
  (``resbench.results.stats``; the generator is seeded from the board seed and the submission
  file's SHA-256, so a row's interval does not depend on the other rows);
- **P(> promp)**: the probability of improvement ``P(X > Y) + ½ P(X = Y)`` over the ``promp``
  submission (``spec.method.name``) of the same task spec, engine and protocol — scored on the
  same episodes; with several, the one with most seeds, then the newest, then by file name;
  none for the baseline itself or when there is none;
- **verified**: from the verification file (``resbench.leaderboard.verifications``).

Rows are ranked per task by IQM (ties share a rank), then CI low end, method name and file.
``out_dir`` receives ``board.json`` (``BOARD_SCHEMA``: the rows, skipped files, curve images),
``index.html`` and ``curves/<task>.png`` (``resbench.leaderboard.render``). The site is built in a
temp folder beside ``out_dir`` and renamed into place; an existing ``out_dir`` is replaced only
if it holds a board (``board.json``) or nothing.
"""

from __future__ import annotations

import datetime as dt
import hashlib
import json
import os
import shutil
import tempfile
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from resbench.args import UsageError
from resbench.leaderboard import render
from resbench.leaderboard.problems import safe_text
from resbench.leaderboard.schema import Submission
from resbench.leaderboard.validate import validate_file
from resbench.leaderboard.verifications import (CLAIM_TOL, VerificationEntry, claimed_score,
                                                load_verifications)
from resbench.results import stats
from resbench.results.hashing import short_hash

BOARD_SCHEMA = "resbench.board/1"
BASELINE = "promp"
"""The method (``spec.method.name``) every row is compared with."""
MAX_SUBMISSION_FILES = 10_000
BOOTSTRAP_REPS = 2000
CONFIDENCE = 0.95


class BoardError(UsageError):
    """The board cannot be built as asked (bad folders); the message says what to do."""


@dataclass(frozen=True)
class Entry:
    """A valid submission file."""

    file: str
    """Path relative to SUBMISSIONS_DIR (POSIX), the key of its verification entry."""
    sha256: str
    """SHA-256 of the file."""
    sub: Submission


@dataclass(frozen=True)
class Skipped:
    """A file under SUBMISSIONS_DIR that is not on the board."""

    file: str
    reason: str


@dataclass(frozen=True)
class BoardRow:
    """One submission on the board (the rows of ``board.json``)."""

    task: str
    rank: int
    """1 = best IQM of the task; ties share a rank."""
    method: str
    """Display name (raw text; escaped when rendered)."""
    method_id: str
    """The records' method (``spec.method.name``)."""
    iqm: float
    ci_low: float
    ci_high: float
    poi: float | None
    """P(> promp); ``None`` without a comparable baseline or for the baseline itself."""
    baseline_file: str | None
    backend: str
    backend_version: str
    verified: bool
    remeasured_ci: list[float] | None
    date: str
    """Day the submission was created (ISO)."""
    links: list[str]
    description: str
    seeds: int
    """Number of seeds."""
    eval_episodes: int
    train_episodes: int
    protocol: str
    spec_hash: str
    file: str


def read_submissions(submissions_dir: Path, exclude: Path | None = None
                     ) -> tuple[list[Entry], list[Skipped]]:
    """Validate every candidate file (module docstring): ``(entries, skipped)``."""
    root = Path(submissions_dir)
    if not root.is_dir():
        raise BoardError(f"no submissions folder {root}")
    excl = exclude.resolve() if exclude is not None else None
    files = []
    for p in sorted(root.rglob("*.json")):
        rel = p.relative_to(root)
        if any(part.startswith(".") for part in rel.parts):
            continue
        if excl is not None and (p.resolve() == excl or excl in p.resolve().parents):
            continue
        files.append((p, rel.as_posix()))
        if len(files) > MAX_SUBMISSION_FILES:
            raise BoardError(f"more than {MAX_SUBMISSION_FILES} JSON files under {root}")
    entries: list[Entry] = []
    bad: list[tuple[Path, str]] = []
    for p, rel in files:
        if p.is_symlink():
            bad.append((p, "a symbolic link; submissions are plain files"))
            continue
        sub, problems = validate_file(p)
        if sub is None:
            path, msg = problems[0]
            more = f" (+{len(problems) - 1} more)" if len(problems) > 1 else ""
            bad.append((p, f"{path}: {msg}{more}"))
            continue
        entries.append(Entry(rel, hashlib.sha256(p.read_bytes()).hexdigest(), sub))
    artifact_files = {(root / e.file).parent.resolve() / f.name
                      for e in entries if e.sub.artifact for f in e.sub.artifact.files}
    skipped = [Skipped(p.relative_to(root).as_posix(), safe_text(reason))
               for p, reason in bad if p.resolve() not in artifact_files]
    return entries, skipped


def _group(sub: Submission) -> tuple:
    """Rows comparable by PoI: same task spec, engine and protocol (hence the same episodes)."""
    spec = sub.spec
    return (spec.task.id, short_hash(spec.task.model_dump(mode="json")), spec.backend,
            short_hash(spec.protocol.model_dump(mode="json")))


def _baselines(entries: list[Entry]) -> dict[tuple, Entry]:
    out: dict[tuple, Entry] = {}
    for e in sorted(entries, key=lambda e: (len(e.sub.seeds), e.sub.created, e.file)):
        if e.sub.spec.method.name == BASELINE:
            out[_group(e.sub)] = e  # the last one wins: most seeds, newest, last file name
    return out


def _verified(e: Entry, iqm: float, v: VerificationEntry | None) -> bool:
    """Whether entry ``v`` vouches for this very file and its numbers (``verifications``)."""
    if v is None or not v.verified:
        return False
    want = claimed_score(v, {s.seed: s.success_rate for s in e.sub.seeds}, iqm)
    return (want is not None and abs(v.claimed - want) <= CLAIM_TOL
            and (v.submission_sha256 is None or v.submission_sha256 == e.sha256))


def score_rows(entries: list[Entry], verifications: dict[str, VerificationEntry] | None = None,
               seed: int = 0, reps: int = BOOTSTRAP_REPS) -> list[BoardRow]:
    """The board's rows (module docstring), sorted by task then rank."""
    verifications = verifications or {}
    base = _baselines(entries)
    unranked = []
    for e in entries:
        sub = e.sub
        x = np.asarray(sub.scores, dtype=float)
        iqm = stats.iqm(x)
        rng = np.random.default_rng(stats.derive_seed(seed, "board", e.sha256))
        lo, hi = stats.stratified_bootstrap_ci(x, stats.iqm, rng, reps=reps,
                                               confidence=CONFIDENCE)
        b = base.get(_group(sub))
        poi = None if b is None or b is e else stats.probability_of_improvement(
            x, np.asarray(b.sub.scores, dtype=float))
        v = verifications.get(e.file)
        unranked.append(BoardRow(
            task=sub.task.id, rank=0, method=sub.method.name, method_id=sub.spec.method.name,
            iqm=iqm, ci_low=lo, ci_high=hi, poi=poi,
            baseline_file=None if poi is None else b.file,
            backend=sub.backend.name, backend_version=sub.backend.version,
            verified=_verified(e, iqm, v),
            remeasured_ci=list(v.remeasured_ci) if v is not None and v.remeasured_ci else None,
            date=sub.created.date().isoformat(), links=list(sub.method.links),
            description=sub.method.description, seeds=len(sub.seeds),
            eval_episodes=sub.protocol.eval_episodes, train_episodes=sub.spec.train_episodes,
            protocol=sub.protocol.name, spec_hash=sub.task.spec_hash, file=e.file))
    rows: list[BoardRow] = []
    for task in sorted({r.task for r in unranked}):
        ordered = sorted((r for r in unranked if r.task == task),
                         key=lambda r: (-r.iqm, -r.ci_low, r.method, r.file))
        for i, r in enumerate(ordered):
            rank = i + 1 if i == 0 or r.iqm != ordered[i - 1].iqm else rows[-1].rank
            rows.append(BoardRow(**{**asdict(r), "rank": rank}))
    return rows


def _check_out(out: Path, submissions_dir: Path) -> None:
    sd = submissions_dir.resolve()
    if out.resolve() == sd or out.resolve() in sd.parents:
        raise BoardError(f"--out {out}: would replace the submissions folder {submissions_dir}")
    if out.is_symlink() or (out.exists() and not out.is_dir()):
        raise BoardError(f"--out {out}: exists and is not a folder")
    if out.is_dir() and any(out.iterdir()) and not (out / "board.json").is_file():
        raise BoardError(f"--out {out}: a non-empty folder that holds no board; give a new or "
                         f"empty folder (it is replaced as a whole)")


def build_board(submissions_dir: Path | str, out_dir: Path | str,
                verifications: Path | str | None = None, seed: int = 0,
                reps: int = BOOTSTRAP_REPS) -> Path:
    """Build the static site of SUBMISSIONS_DIR in ``out_dir`` (module docstring); returns
    ``out_dir``. ``verifications``: a verification file or ``None``."""
    root, out = Path(submissions_dir), Path(out_dir)
    _check_out(out, root)
    ver = load_verifications(verifications) if verifications is not None else {}
    entries, skipped = read_submissions(root, exclude=out)
    rows = score_rows(entries, ver, seed=seed, reps=reps)
    files = {e.file for e in entries}
    parent = out.absolute().parent
    parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".tmp", dir=parent))
    try:
        curves = render.write_curves(entries, rows, tmp)
        board = {
            "schema": BOARD_SCHEMA,
            "built": dt.datetime.now(dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
            "baseline": BASELINE,
            "bootstrap": {"seed": seed, "reps": reps, "confidence": CONFIDENCE},
            "rows": [asdict(r) for r in rows],
            "skipped": [asdict(s) for s in skipped],
            "curves": curves,
            "verifications_unmatched": sorted(k for k in ver if k not in files),
        }
        (tmp / "board.json").write_text(json.dumps(board, indent=1, allow_nan=False,
                                                   ensure_ascii=False) + "\n", encoding="utf-8")
        (tmp / "index.html").write_text(render.render_html(board), encoding="utf-8")
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o777 & ~umask)
        _swap_into_place(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out


def _swap_into_place(tmp: Path, out: Path) -> None:
    """Rename ``tmp`` to ``out``; an existing ``out`` is renamed away first, then removed."""
    if not out.exists():
        os.rename(tmp, out)
        return
    old = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".old", dir=out.absolute().parent))
    os.rmdir(old)
    os.rename(out, old)
    try:
        os.rename(tmp, out)
    except OSError:
        os.rename(old, out)
        raise
    shutil.rmtree(old, ignore_errors=True)
