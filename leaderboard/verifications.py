"""The verification file: what ``leaderboard verify`` re-measured, read by ``leaderboard build``.

Format: one JSON object keyed by the submission's path relative to the board's SUBMISSIONS_DIR,
in POSIX form — for a flat folder simply its file name — each value an object::

    {
      "alice.json": {
        "verified": true,                  # the claimed score lies inside the re-measured CI
        "claimed": 0.62,                   # the score the submission claims (see "seed")
        "remeasured_ci": [0.55, 0.71],     # 95 % CI of the score re-measured on hidden seeds
        "seed": 3,                         # optional: the seed whose policy (the artifact) was
                                           #   re-measured; "claimed" is then that seed's
                                           #   success rate, without it the IQM across seeds
        "remeasured": 0.63,                # optional: the re-measured score
        "hidden_episodes": 100,            # optional: hidden episodes re-measured
        "submission_sha256": "…64 hex…",   # optional: SHA-256 of the submission file verified
        "checked": "2025-01-01T00:00:00Z", # optional: when
        "detail": "…"                      # optional: text, e.g. why it could not be verified
      },
      "bob/submission.json": {"verified": false, "claimed": 0.9, "remeasured_ci": null,
                              "detail": "no artifact"}
    }

Rules (checked when read): ``verified`` true needs ``remeasured_ci`` with
``lo <= claimed <= hi``; rates lie in [0, 1] and ``lo <= hi``; unknown fields are refused. The
board marks a row verified only if its entry says so, its ``claimed`` equals the submission's own
number (the success rate of ``seed``, or the IQM the board computes) to 1e-9 and, when
``submission_sha256`` is given, the file's SHA-256 matches — so an entry never vouches for a
submission edited after it was verified.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Mapping

from pydantic import (AwareDatetime, BaseModel, ConfigDict, Field, RootModel, StrictBool,
                      StrictInt, StringConstraints, ValidationError, model_validator)
from pydantic_core import PydanticCustomError

from resbench.args import UsageError
from resbench.leaderboard.problems import error_problems
from resbench.leaderboard.schema import Description, Rate, RootSeed, Sha256, check_text
from resbench.core.atomic import atomic_write

MAX_HIDDEN_EPISODES = 10 ** 7
MAX_VERIFICATIONS_BYTES = 10 * 2 ** 20
MAX_ENTRIES = 10_000
CLAIM_TOL = 1e-9
"""An entry's ``claimed`` must equal the submission's number to this tolerance."""


class VerificationEntry(BaseModel):
    """The outcome of verifying one submission (module docstring)."""

    model_config = ConfigDict(extra="forbid", frozen=True, use_attribute_docstrings=True)

    verified: StrictBool
    """True when the claimed score lies inside the re-measured confidence interval."""
    claimed: Rate
    """The score the submission claims: the success rate of ``seed``, or the IQM."""
    remeasured_ci: tuple[Rate, Rate] | None = None
    """``[lo, hi]``: the 95 % CI of the score re-measured on hidden seeds; null if none."""
    seed: RootSeed | None = None
    """The seed whose policy was re-measured (``claimed`` is its success rate); ``None``: the
    claim is the IQM across seeds."""
    remeasured: Rate | None = None
    """The re-measured score."""
    hidden_episodes: Annotated[StrictInt, Field(ge=1, le=MAX_HIDDEN_EPISODES)] | None = None
    """Hidden evaluation episodes re-measured."""
    submission_sha256: Sha256 | None = None
    """SHA-256 of the submission file that was verified."""
    checked: AwareDatetime | None = None
    """When it was verified."""
    detail: Description = ""
    """Free text (e.g. why verification failed)."""

    @model_validator(mode="after")
    def _rules(self) -> "VerificationEntry":
        ci = self.remeasured_ci
        if ci is not None and ci[0] > ci[1]:
            raise PydanticCustomError("ci", "remeasured_ci must be [lo, hi] with lo <= hi")
        if self.verified and (ci is None or not ci[0] <= self.claimed <= ci[1]):
            raise PydanticCustomError("verified", "verified is true only when claimed lies in "
                                                  "remeasured_ci")
        return self


def claimed_score(entry: VerificationEntry, seeds: dict[int, float], iqm: float) -> float | None:
    """What ``entry.claimed`` must equal for a submission with per-seed rates ``seeds`` and IQM
    ``iqm``: the rate of ``entry.seed``, or the IQM; ``None`` if that seed is not listed."""
    return iqm if entry.seed is None else seeds.get(entry.seed)


class VerificationError(UsageError):
    """A verification file that cannot be read; the message says where and why."""


Key = Annotated[str, StringConstraints(min_length=1, max_length=500)]


class Verifications(RootModel[Annotated[dict[Key, VerificationEntry],
                                        Field(max_length=MAX_ENTRIES)]]):
    """The whole file: submission path → entry."""


def parse_verifications(data: object) -> dict[str, VerificationEntry]:
    """Entries of already-parsed JSON; ``VerificationError`` names the first problems."""
    try:
        entries = Verifications.model_validate(data).root
    except ValidationError as e:
        probs = error_problems(e)
        shown = "; ".join(f"{p}: {m}" for p, m in probs[:3])
        raise VerificationError(f"verification file: {shown}") from None
    for k in entries:
        check_text(k)
        if k.startswith("/") or "\\" in k or ".." in k.split("/"):
            raise VerificationError(f"verification file: key {k!r} is not a path relative to "
                                    f"the submissions folder")
    return dict(entries)


def load_verifications(path: Path | str) -> dict[str, VerificationEntry]:
    """Read a verification file (module docstring) as hostile data, like a submission."""
    from resbench.leaderboard.validate import read_json_file
    data, problems = read_json_file(path, MAX_VERIFICATIONS_BYTES, max_depth=6)
    if problems:
        raise VerificationError(f"--verifications {path}: {problems[0][1]}")
    try:
        return parse_verifications(data)
    except VerificationError as e:
        raise VerificationError(f"--verifications {path}: {e}") from None


def write_verifications(path: Path | str, entries: Mapping[str, VerificationEntry]) -> Path:
    """Write ``entries`` atomically in the format above (for ``leaderboard verify``)."""
    data = {k: v.model_dump(mode="json", exclude_none=True) for k, v in sorted(entries.items())}
    parse_verifications(json.loads(json.dumps(data)))
    with atomic_write(path) as f:
        json.dump(data, f, indent=1, allow_nan=False)
        f.write("\n")
    return Path(path)
