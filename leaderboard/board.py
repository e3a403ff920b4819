"""The static leaderboard: ``build_board(submissions_dir, out_dir) -> out_dir``.

Every ``*.json`` under SUBMISSIONS_DIR (not under hidden folders or the output folder, not a
symlink, not named ``policy.json``: that name is a policy's, ``submit`` refuses it) is read with ``validate_file``; an invalid one is listed as skipped with the reason and
never stops the build (JSON files that a valid submission lists as its policies' files are not
submissions and are not listed). Per valid submission:

- **score**: the IQM across seeds of the **re-measured** success rates (each seed's policy on its
  hidden episodes, from the verification file, ``resbench.leaderboard.verifications``) with its
  **95 % stratified-bootstrap percentile CI** (``resbench.results.stats``; the generator is
  seeded from the board seed and the submission file's SHA-256, so a row's interval does not
  depend on the other rows) — only where an entry vouches for this very file;
- **claim**: the same IQM and CI of the claimed per-seed success rates (public episodes);
- **P(> promp)**: the probability of improvement ``P(X > Y) + ½ P(X = Y)`` of the claims over
  the ``promp`` submission (``spec.method.name``) of the same task spec, engine and protocol —
  scored on the same public episodes; with several, the one with most seeds, then the newest,
  then by file name; none for the baseline itself or when there is none;
- **verification**: ``verified``, ``failed`` or ``none``.

One table per task × engine. Its verified rows are ranked by score (ties share a rank), then CI
low end, method name and file; rows that failed or were never verified follow, unranked (failed
first, then by claim): a claim never ranks above a re-measurement. ``out_dir`` receives
``board.json`` (``BOARD_SCHEMA``: the rows, skipped files, curve images), ``index.html`` and
``curves/<task>--<engine>.png`` (``resbench.leaderboard.render``). The site is built in a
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
from resbench.leaderboard.agreement import TEST_NAME
from resbench.leaderboard.problems import safe_text
from resbench.leaderboard.schema import POLICY_SIDECAR, Submission, seed_folder
from resbench.leaderboard.validate import validate_file
from resbench.leaderboard.verifications import VerificationEntry, load_verifications
from resbench.results import stats
from resbench.results.hashing import short_hash

BOARD_SCHEMA = "resbench.board/2"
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
    backend: str
    """Engine: the board has one table per task × engine."""
    rank: int | None
    """1 = best re-measured IQM of the task × engine among verified rows (ties share a rank);
    ``None`` for a row that is not verified (listed apart, never ranked)."""
    verification: str
    """``verified``; ``failed`` (re-measured, the claims disagree); ``none`` (never verified,
    or its entry is of another file)."""
    method: str
    """Display name (raw text; escaped when rendered)."""
    method_id: str
    """The records' method (``spec.method.name``)."""
    score: float | None
    """IQM across seeds of the **re-measured** success rates (hidden episodes); ``None``
    without a matching verification entry."""
    score_ci: list[float] | None
    """95 % stratified-bootstrap CI of ``score``."""
    claim: float
    """IQM across seeds of the claimed success rates (the public evaluation set)."""
    claim_ci: list[float]
    poi: float | None
    """P(> promp) on the claims (the same public episodes as the baseline's); ``None`` without
    a comparable baseline or for the baseline itself."""
    baseline_file: str | None
    backend_version: str
    checked: str | None
    """Day of the verification (ISO), if any."""
    date: str
    """Day the submission was created (ISO)."""
    links: list[str]
    description: str
    seeds: int
    """Number of seeds."""
    eval_episodes: int
    hidden_episodes: int | None
    """Hidden episodes re-measured per seed (the smallest, if they differ)."""
    has_policies: bool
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
        if any(part.startswith(".") for part in rel.parts) or p.name == POLICY_SIDECAR:
            continue                  # policy.json is a policy's file, never a submission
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
    artifact_files = {(root / e.file).parent.resolve() / seed_folder(s.seed) / f.name
                      for e in entries for s in e.sub.seeds if s.artifact
                      for f in s.artifact.files}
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


def _matching(e: Entry, v: VerificationEntry | None) -> VerificationEntry | None:
    """``v`` if it is about this very file and its claims (``verifications``), else ``None``."""
    claimed = {s.seed: (sum(x.success for x in s.episodes), len(s.episodes)) for s in e.sub.seeds}
    return v if v is not None and v.vouches_for(e.sha256, claimed) else None


def _iqm_ci(x, seed: int, tag: str, sha: str, reps: int) -> tuple[float, list[float]]:
    x = np.asarray(x, dtype=float)
    rng = np.random.default_rng(stats.derive_seed(seed, tag, sha))
    lo, hi = stats.stratified_bootstrap_ci(x, stats.iqm, rng, reps=reps, confidence=CONFIDENCE)
    return stats.iqm(x), [lo, hi]


def score_rows(entries: list[Entry], verifications: dict[str, VerificationEntry] | None = None,
               seed: int = 0, reps: int = BOOTSTRAP_REPS) -> list[BoardRow]:
    """The board's rows (module docstring), sorted by task, engine, then verified rows by rank
    and the others after them by claim."""
    verifications = verifications or {}
    base = _baselines(entries)
    unranked = []
    for e in entries:
        sub = e.sub
        claim, claim_ci = _iqm_ci(sub.scores, seed, "board", e.sha256, reps)
        b = base.get(_group(sub))
        poi = None if b is None or b is e else stats.probability_of_improvement(
            np.asarray(sub.scores, dtype=float), np.asarray(b.sub.scores, dtype=float))
        v = _matching(e, verifications.get(e.file))
        score = score_ci = None
        if v is not None:
            by_seed = {c.seed: c for c in v.seeds}
            score, score_ci = _iqm_ci([by_seed[s.seed].remeasured for s in sub.seeds], seed,
                                      "board-remeasured", e.sha256, reps)
        unranked.append(BoardRow(
            task=sub.task.id, backend=sub.backend.name, rank=None,
            verification="none" if v is None else "verified" if v.verified else "failed",
            method=sub.method.name, method_id=sub.spec.method.name, score=score,
            score_ci=score_ci, claim=claim, claim_ci=claim_ci, poi=poi,
            baseline_file=None if poi is None else b.file, backend_version=sub.backend.version,
            checked=None if v is None else v.checked.date().isoformat(),
            date=sub.created.date().isoformat(), links=list(sub.method.links),
            description=sub.method.description, seeds=len(sub.seeds),
            eval_episodes=sub.protocol.eval_episodes,
            hidden_episodes=None if v is None else min(c.hidden_episodes for c in v.seeds),
            has_policies=sub.has_policies, train_episodes=sub.spec.train_episodes,
            protocol=sub.protocol.name, spec_hash=sub.task.spec_hash, file=e.file))
    rows: list[BoardRow] = []
    for task, backend in sorted({(r.task, r.backend) for r in unranked}):
        group = [r for r in unranked if (r.task, r.backend) == (task, backend)]
        ranked = sorted((r for r in group if r.verification == "verified"),
                        key=lambda r: (-r.score, -r.score_ci[0], r.method, r.file))
        for i, r in enumerate(ranked):
            rank = i + 1 if i == 0 or r.score != ranked[i - 1].score else rows[-1].rank
            rows.append(BoardRow(**{**asdict(r), "rank": rank}))
        rows.extend(sorted((r for r in group if r.verification != "verified"),
                           key=lambda r: (r.verification != "failed", -r.claim, r.method,
                                          r.file)))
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
            "test": TEST_NAME,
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
