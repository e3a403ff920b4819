"""The verification file: what ``leaderboard verify`` re-measured, read by ``leaderboard build``.

Format: one JSON object keyed by the submission's path relative to the board's SUBMISSIONS_DIR,
in POSIX form — for a flat folder simply its file name — each value an object::

    {
      "rvg/submission.json": {
        "verified": true,                    # Holm rejects none of the seeds' hypotheses
        "test": "fisher-exact per seed + exact stratified pooled, holm, alpha 0.05",
        "alpha": 0.05,
        "seeds": [{"seed": 0,
                   "claimed_successes": 23, "public_episodes": 50,   # the submission's claim
                   "hidden_successes": 95, "hidden_episodes": 200,  # the re-measurement
                   "p_value": 0.71, "rejected": false}, …],         # every seed it claims
        "pooled_p": 0.64,
        "submission_sha256": "…64 hex…",     # the file that was verified
        "checked": "2026-12-24T00:00:00Z",
        "detail": "…"
      }
    }

Rules (checked when read): unknown fields are refused; counts lie in ``[0, episodes]``; each seed
once; ``verified`` is what ``agreement`` decides from the counts (a hand-edited ``true`` beside
disagreeing counts is refused). The board marks a row verified only if its entry says so, its
``submission_sha256`` is the file's and its seeds' claimed counts are the file's own — so an
entry never vouches for a submission edited after it was verified. The board's score is the
re-measured one: per seed ``hidden_successes / hidden_episodes``.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Mapping

from pydantic import (AwareDatetime, BaseModel, ConfigDict, Field, RootModel, StrictBool,
                      StrictInt, StringConstraints, ValidationError, model_validator)
from pydantic_core import PydanticCustomError

from resbench.args import UsageError
from resbench.leaderboard.agreement import REPLAY_TOLERANCE, SeedCounts, agreement
from resbench.leaderboard.problems import error_problems
from resbench.leaderboard.schema import (MAX_EPISODES, MAX_SEEDS, Description, Rate, RootSeed,
                                         Sha256, check_text)
from resbench.core.atomic import atomic_write

MAX_HIDDEN_EPISODES = 10 ** 6
MAX_VERIFICATIONS_BYTES = 10 * 2 ** 20
MAX_ENTRIES = 10_000
Count = Annotated[StrictInt, Field(ge=0, le=MAX_HIDDEN_EPISODES)]
Positive = Annotated[StrictInt, Field(ge=1, le=MAX_HIDDEN_EPISODES)]


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, use_attribute_docstrings=True)


class SeedCheck(_Model):
    """One seed's claim and re-measurement."""

    seed: RootSeed
    claimed_successes: Count
    """Successes the submission claims on the public evaluation set."""
    public_episodes: Annotated[StrictInt, Field(ge=1, le=MAX_EPISODES)]
    hidden_successes: Count
    """Successes of the seed's policy on its hidden episodes."""
    hidden_episodes: Positive
    p_value: Rate
    """Two-sided Fisher exact p-value of this seed."""
    rejected: StrictBool
    """Whether Holm rejects this seed's hypothesis."""
    replay_mismatches: Annotated[StrictInt, Field(ge=0, le=MAX_EPISODES)] | None = None
    """Public episodes whose replayed success differs from the claim (None: an entry made
    before the replay existed, which cannot be verified)."""

    @model_validator(mode="after")
    def _counts(self) -> "SeedCheck":
        if self.claimed_successes > self.public_episodes or \
                self.hidden_successes > self.hidden_episodes:
            raise PydanticCustomError("counts", "successes cannot exceed episodes")
        return self

    @property
    def remeasured(self) -> float:
        """The re-measured success rate."""
        return self.hidden_successes / self.hidden_episodes


class VerificationEntry(_Model):
    """The outcome of verifying one submission (module docstring)."""

    verified: StrictBool
    """True when the test rejects none of the seeds' claims (nor the pooled one)."""
    test: Annotated[str, StringConstraints(max_length=200)]
    """The test's name (``agreement.TEST_NAME``)."""
    alpha: Annotated[float, Field(gt=0, lt=1)]
    """Family-wise error level."""
    seeds: Annotated[list[SeedCheck], Field(min_length=1, max_length=MAX_SEEDS)]
    """Every seed the submission claims."""
    pooled_p: Rate
    """Two-sided p-value of the pooled test."""
    submission_sha256: Sha256
    """SHA-256 of the submission file that was verified."""
    checked: AwareDatetime
    """When it was verified."""
    detail: Description = ""
    """Free text: what was found."""

    @model_validator(mode="after")
    def _rules(self) -> "VerificationEntry":
        if len({s.seed for s in self.seeds}) != len(self.seeds):
            raise PydanticCustomError("seeds", "each seed once")
        decided = agreement([SeedCounts(s.seed, s.claimed_successes, s.public_episodes,
                                        s.hidden_successes, s.hidden_episodes)
                             for s in self.seeds], self.alpha).verified and all(
            s.replay_mismatches is not None and s.replay_mismatches <= REPLAY_TOLERANCE
            for s in self.seeds)
        if decided != self.verified:
            raise PydanticCustomError("verified", "verified must be what the test decides from "
                                                  "the counts ({decided})",
                                      {"decided": decided})
        return self

    def vouches_for(self, sha256: str, claimed: dict[int, tuple[int, int]]) -> bool:
        """Whether this entry is about the file with ``sha256`` whose seeds claim
        ``claimed[seed] = (successes, episodes)``."""
        return (self.submission_sha256 == sha256 and
                {s.seed: (s.claimed_successes, s.public_episodes) for s in self.seeds} == claimed)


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
