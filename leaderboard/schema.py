"""Leaderboard submissions: the pydantic v2 models of ``resbench.submission/1``.

A submission is data — what a researcher claims, in a form anyone can check: the task and its
resolved spec (hashed), the protocol, per seed the per-episode outcomes on the protocol's held-out
evaluation set and the learning curve, the code and package versions that produced them, and
optionally, per seed, that seed's policy (safetensors weights + JSON files naming one of the
suite's policy classes) stored in the folder ``seed-<seed>/`` beside the submission JSON (a
residual-PPO policy with its BC prior in ``seed-<seed>/prior/``: ``PRIOR_FILES``, the one
sub-folder an artifact may hold), so that ``leaderboard verify`` can re-measure every seed it
claims. Nothing in it is ever executed or
unpickled.

Layout (``schema_version = "resbench.submission/2"``)::

    {
      "schema_version": "resbench.submission/2",
      "task": {"id": "block-insertion-v1", "version": 1, "spec_hash": "…12 hex…"},
      "protocol": {"name": "resbench-eval/1", "version": 1, "eval_episodes": 50},
      "method": {"name": "any text", "description": "…", "links": ["https://…"]},
      "backend": {"name": "pybullet", "version": "3.2.7"},
      "seeds": [{"seed": 0, "train_episodes": 200, "success_rate": 0.62,
                 "episodes": [{"seed", "success", "return", "length"}, …],
                 "curve": [{"train_episodes", "success_rate", "eval_episodes"}, …],
                 "artifact": null | {"policy_class": "residual-sac",      # in seed-0/
                                     "files": [{"name": "policy.json", "sha256": "…",
                                                "bytes": 1330}, …]}}, …],
      "versions": {"numpy": "2.4.6", "ray": null, …},
      "code": {"source_hash": "…", "git_commit": "…" | null, "git_dirty": false},
      "created": "2025-01-01T00:00:00Z",
      "spec": {"task": {…}, "method": {…}, "protocol": {…}, "backend", "train_episodes"}
    }

Format ``/1`` carried one policy for the whole submission (of one seed), so the other seeds'
claims could not be re-measured; it is refused with what to do.

``spec`` is the records' resolved spec (task spec and config, method config, protocol, engine,
budget) and ``task.spec_hash`` its hash (``resbench.results.hashing.short_hash``), the same as the
records' ``spec_hash``: a verifier rebuilds the task from it, and an edited spec no longer matches.

Every model forbids unknown fields; numbers are finite and bounded, strings and lists bounded
(``MAX_*`` below); a submission holds at least ``MIN_SEEDS`` seeds. What one field cannot check,
``consistency_problems`` (run by ``Submission`` after its fields validate) does: a protocol other
than the suite's; summary fields (``task``, ``protocol``, ``backend``) that disagree with
``spec``; a ``task.spec_hash`` that is not the hash of ``spec``; per seed, a budget other than the
spec's, episodes that are not exactly the protocol's evaluation set for that seed
(``Protocol.eval_seeds``), a success rate that does not follow from the episodes, and a curve
that does not increase or does not end at the score; seeds listed twice; policies for some seeds
but not all, or of more than one policy class.

The JSON Schema of these models is committed as ``submission.schema.json`` beside this module and
a test checks that it equals ``Submission.model_json_schema()``. After changing a model, regenerate
it with::

    .venv/bin/python -m resbench.leaderboard.schema
"""

from __future__ import annotations

import json
import math
import unicodedata
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import (AfterValidator, AwareDatetime, BaseModel, BeforeValidator, ConfigDict,
                      Field, JsonValue,
                      StrictBool, StrictInt, StrictStr, StringConstraints,
                      model_validator)
from pydantic_core import PydanticCustomError

from resbench.protocol import (INDEX_LIMIT, PROTOCOL_NAME, PROTOCOL_VERSION, ROOT_SEED_LIMIT,
                               Protocol, ProtocolError)
from resbench.results.hashing import short_hash

SCHEMA_VERSION = "resbench.submission/2"
SCHEMA_PATH = Path(__file__).with_name("submission.schema.json")
"""The committed JSON Schema (regenerate: ``python -m resbench.leaderboard.schema``)."""

MIN_SEEDS = 3
"""Fewest seeds a submission may hold: an IQM and its bootstrap CI over 1–2 runs say nothing."""
MAX_SEEDS = 100
MAX_EPISODES = 10_000
"""Most evaluation episodes per seed (the protocol's ``eval_episodes`` is bounded alike)."""
MAX_CURVE_POINTS = 1_000
MAX_LINKS = 10
MAX_URL = 500
MAX_NAME = 80
MAX_DESCRIPTION = 1_000
MAX_VERSIONS = 100
MAX_FILES = 32
MAX_FILE_NAME = 100
MAX_POLICY_PARAMETERS = 4_000_000
"""Most parameters (tensor elements) of a policy's weights, and of the network its
``policy.json`` describes (``resbench.leaderboard.architecture``; a residual-PPO policy's actor
and BC prior counted together). The suite's policies hold ≈ 77 600 (residual SAC's actor,
``net_arch [256, 256]``), ≈ 5 000–88 000 (BC priors) and 205 671 (residual PPO on the hand tasks
at its default architecture: actor 117 863, ``hidden_dims [256, 256, 128]``, obs 62, act 22 on
write-on-paper, + prior 87 808): the cap is ≈ 19× the largest, room for a [1024, 1024, 1024]
MLP (≈ 2.2 M), and a loader's allocation stays below ≈ 0.2 GB even with the critics a
residual-SAC loader builds beside the actor."""
MAX_WEIGHTS_BYTES = 32 * 2 ** 20
"""Largest artifact file (bytes): ``MAX_POLICY_PARAMETERS`` float64 values and their header fit
(the suite's residual-SAC policy file has 310 952 bytes, residual PPO's 472 472 and its prior's
352 272)."""
MAX_ARTIFACT_BYTES = MAX_WEIGHTS_BYTES
"""Largest artifact file (bytes), JSON or weights."""
MAX_ABS_RETURN = 1e15
MAX_COUNT = 10 ** 9
"""Bound of episode lengths and training-episode counts."""
MAX_JSON_NODES = 5_000
MAX_JSON_DEPTH = 16
MAX_JSON_STRING = 1_000
"""Bounds of the free-form parts of ``spec`` (task spec and config, method config)."""

ARTIFACT_SUFFIXES = (".json", ".safetensors")
"""The only artifact file types: JSON configs and safetensors weights (never pickles)."""
POLICY_SIDECAR = "policy.json"
"""The artifact file naming the policy class (``resbench.runner.POLICY_SIDECAR``)."""
POLICY_WEIGHTS = "policy.safetensors"
"""The artifact file holding the policy's weights (what every policy loader reads)."""

# Patterns are written for both pydantic's Rust regex engine and ECMA-262 (JSON Schema users).
TASK_ID_PATTERN = r"^[a-z][a-z0-9]*(?:-[a-z0-9]+)*-v[0-9]+$"
"""``resbench.tasks.registry.TASK_ID_RE`` without its named groups (a test keeps them equal)."""
METHOD_ID_PATTERN = r"^[a-z0-9][a-z0-9@._+-]{0,79}$"
"""A registered method's name, or ``benchmark eval``'s ``<method>@<engine>``."""
FILE_NAME_PATTERN = r"^[A-Za-z0-9_-][A-Za-z0-9._-]{0,88}\.(json|safetensors)$"
"""A plain file name beside the submission: no separator, no leading dot, ``..`` refused too."""
PRIOR_DIR = "prior"
"""The one sub-folder an artifact may hold: a residual-PPO policy's BC prior
(``resbench.baselines.ppo.checkpoint.save_policy``)."""
PRIOR_FILES = (f"{PRIOR_DIR}/{POLICY_SIDECAR}", f"{PRIOR_DIR}/{POLICY_WEIGHTS}")
"""The prior's files, the only artifact file names with a folder in them."""
PRIOR_CLASSES = ("residual-ppo",)
"""Policy classes whose artifact holds ``PRIOR_FILES`` (and no other class's may)."""
ARTIFACT_FILE_PATTERN = (r"^(?:[A-Za-z0-9_-][A-Za-z0-9._-]{0,88}\.(json|safetensors)"
                         r"|prior/policy\.(json|safetensors))$")
"""An artifact file's name: a plain file name (``FILE_NAME_PATTERN``) or one of
``PRIOR_FILES``; no other separator, no absolute path, ``..`` refused too."""


_BIDI = set("\u202a\u202b\u202c\u202d\u202e\u2066\u2067\u2068\u2069")


def check_text(s: str, multiline: bool = False) -> str:
    """``s`` if it is valid Unicode without control characters (newlines and tabs allowed when
    ``multiline``) or bidirectional overrides; else a ``PydanticCustomError``."""
    try:
        s.encode("utf-8")
    except UnicodeEncodeError:
        raise PydanticCustomError("text_encoding",
                                  "text must be valid Unicode (a lone surrogate escape?)")
    for c in s:
        if (unicodedata.category(c) == "Cc" and not (multiline and c in "\n\t")) or c in _BIDI:
            raise PydanticCustomError("text_control",
                                      "text must not hold control characters (found {c})",
                                      {"c": ascii(c)})
    return s


def _clean_text(multiline: bool) -> AfterValidator:
    return AfterValidator(lambda s: check_text(s, multiline))


def _pattern(p: str, max_length: int) -> Any:
    """A strict string type matching ``p`` (pydantic's Rust regex: ``$`` is the very end)."""
    return Annotated[StrictStr, StringConstraints(pattern=p, max_length=max_length)]


def _http_url(u: str) -> str:
    from urllib.parse import urlsplit
    try:
        parts = urlsplit(u)
    except ValueError as e:
        raise PydanticCustomError("url", "not a URL ({e})", {"e": str(e)})
    if parts.scheme not in ("http", "https") or not parts.hostname:
        raise PydanticCustomError("url", "links must be http:// or https:// URLs with a host")
    if any(c.isspace() for c in u) or not u.isascii():
        raise PydanticCustomError("url", "a link must not hold spaces or non-ASCII characters "
                                         "(percent-encode them)")
    return u


def _no_dotdot(name: str) -> str:
    if ".." in name:
        raise PydanticCustomError("file_name", "an artifact file name must not contain '..'")
    return name


def _bounded_json(obj: Any) -> Any:
    """AfterValidator of free-form JSON: bounded depth, size and strings; finite numbers."""
    nodes = 0
    stack = [(obj, 0)]
    while stack:
        x, depth = stack.pop()
        nodes += 1
        if nodes > MAX_JSON_NODES or depth > MAX_JSON_DEPTH:
            raise PydanticCustomError(
                "json_bounds", "free-form JSON must hold at most {n} values nested at most {d} "
                               "deep", {"n": MAX_JSON_NODES, "d": MAX_JSON_DEPTH})
        if isinstance(x, float) and not math.isfinite(x):
            raise PydanticCustomError("finite_number", "numbers must be finite")
        if isinstance(x, int) and not isinstance(x, bool) and abs(x) >= 2 ** 63:
            raise PydanticCustomError("json_bounds", "integers must lie in (-2**63, 2**63)")
        if isinstance(x, str):
            check_text(x, multiline=True)
            if len(x) > MAX_JSON_STRING:
                raise PydanticCustomError("json_bounds", "strings must be at most {n} characters",
                                          {"n": MAX_JSON_STRING})
        elif isinstance(x, dict):
            for k, v in x.items():
                check_text(k)
                if len(k) > MAX_NAME:
                    raise PydanticCustomError("json_bounds", "keys must be at most {n} characters",
                                              {"n": MAX_NAME})
                stack.append((v, depth + 1))
        elif isinstance(x, list):
            stack.extend((v, depth + 1) for v in x)
    return obj


FiniteFloat = Annotated[float, Field(strict=True, allow_inf_nan=False)]
Rate = Annotated[float, Field(strict=True, allow_inf_nan=False, ge=0.0, le=1.0)]
Count = Annotated[StrictInt, Field(ge=0, le=MAX_COUNT)]
RootSeed = Annotated[StrictInt, Field(ge=0, lt=ROOT_SEED_LIMIT)]
Hex12 = _pattern(r"^[0-9a-f]{12}$", 12)
Sha256 = _pattern(r"^[0-9a-f]{64}$", 64)
Name = Annotated[StrictStr, StringConstraints(min_length=1, max_length=MAX_NAME),
                 _clean_text(False)]
Description = Annotated[StrictStr, StringConstraints(max_length=MAX_DESCRIPTION),
                        _clean_text(True)]
Url = Annotated[StrictStr, StringConstraints(min_length=8, max_length=MAX_URL),
                AfterValidator(_http_url)]
PackageName = _pattern(r"^[A-Za-z0-9][A-Za-z0-9._+-]{0,99}$", 100)
Version = _pattern(r"^[A-Za-z0-9][A-Za-z0-9._+!-]{0,99}$", 100)
EngineName = _pattern(r"^[a-z][a-z0-9_-]{0,39}$", 40)
TaskId = _pattern(TASK_ID_PATTERN, MAX_NAME)
MethodId = _pattern(METHOD_ID_PATTERN, MAX_NAME)
ProtocolName = _pattern(r"^[a-z][a-z0-9-]{0,39}/[0-9]{1,6}$", 50)
SourceHash = _pattern(r"^[0-9a-f]{8,64}$", 64)
GitCommit = _pattern(r"^[0-9a-f]{7,64}$", 64)
FileName = Annotated[_pattern(ARTIFACT_FILE_PATTERN, MAX_FILE_NAME), AfterValidator(_no_dotdot)]
PolicyClass = _pattern(r"^[a-z][a-z0-9_-]{0,39}$", 40)
PositiveVersion = Annotated[StrictInt, Field(ge=1, le=10 ** 6)]
EpisodeCount = Annotated[StrictInt, Field(ge=1, le=MAX_EPISODES)]
JsonObject = Annotated[dict[str, JsonValue], AfterValidator(_bounded_json)]


def _current_format(v: Any) -> Any:
    """Format ``/1`` (one policy for all seeds) is refused with what to do."""
    if v == "resbench.submission/1":
        raise PydanticCustomError(
            "schema_version", "format resbench.submission/1 carried one seed's policy only; "
            "rebuild the submission with `benchmark submit RUNS --policies` (format "
            "resbench.submission/2: every seed's policy, each re-measured by verify)")
    return v


def _iso_text(v: Any) -> Any:
    """A date-time is written as ISO 8601 text; a bare number (a Unix time?) is refused."""
    if not isinstance(v, str):
        raise PydanticCustomError("datetime_text", "a date-time must be ISO 8601 text with a "
                                  "time zone, e.g. 2026-01-01T00:00:00Z")
    return v


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, use_attribute_docstrings=True)


class TaskRef(_Model):
    """Which task, and the hash of the resolved spec the submission was produced under."""

    id: TaskId
    """Versioned task id, e.g. ``block-insertion-v1``."""
    version: PositiveVersion
    """The task's version (the ``-vN`` of its id)."""
    spec_hash: Hex12
    """``short_hash(spec)``: the records' ``spec_hash`` (task, method, protocol, engine, budget)."""


class ProtocolRef(_Model):
    """The evaluation protocol the episodes were scored under (``resbench.protocol``)."""

    name: ProtocolName
    """Protocol name and version, e.g. ``resbench-eval/1``."""
    version: PositiveVersion
    """Protocol version."""
    eval_episodes: EpisodeCount
    """Episodes of the held-out evaluation set per seed."""


class MethodInfo(_Model):
    """How the method is shown on the board (free text, escaped when rendered)."""

    name: Name
    """Display name, 1–80 characters of text."""
    description: Description = ""
    """What the method is, at most 1000 characters."""
    links: Annotated[list[Url], Field(max_length=MAX_LINKS)] = []
    """Paper, code: http(s) URLs only."""


class Backend(_Model):
    """The physics engine the episodes ran on."""

    name: EngineName
    """Engine name, e.g. ``pybullet``."""
    version: Version
    """Engine version (``unknown`` when the records did not say)."""


class Episode(_Model):
    """Outcome of one evaluation episode."""

    seed: Annotated[StrictInt, Field(ge=0, lt=2 ** 63)]
    """Reset seed (``resbench.protocol.episode_seed``)."""
    success: StrictBool
    """Whether the task's success conditions held."""
    return_: Annotated[FiniteFloat, Field(alias="return", ge=-MAX_ABS_RETURN,
                                          le=MAX_ABS_RETURN)]
    """Undiscounted episode return."""
    length: Count
    """Steps taken."""


class CurvePoint(_Model):
    """Success rate after ``train_episodes`` training episodes."""

    train_episodes: Count
    """Training episodes before this evaluation."""
    success_rate: Rate
    """Success rate on ``eval_episodes`` episodes of the evaluation set."""
    eval_episodes: EpisodeCount
    """Evaluation episodes of this point (the protocol's curve subset; the last: the full set)."""


class ArtifactFile(_Model):
    """One file of the policy artifact, stored beside the submission JSON."""

    name: FileName
    """Plain file name: ``[A-Za-z0-9._-]``, no leading dot, no ``..``, ending in ``.json`` or
    ``.safetensors``; or, for a residual-PPO policy, ``prior/policy.json`` /
    ``prior/policy.safetensors`` (its BC prior, the one sub-folder an artifact may hold)."""
    sha256: Sha256
    """SHA-256 of the file's bytes, lowercase hex."""
    bytes: Annotated[StrictInt, Field(ge=0, le=MAX_ARTIFACT_BYTES)]
    """File size."""


class Artifact(_Model):
    """A saved policy: safetensors weights + JSON configs; ``policy.json`` names its class.
    The weights define the network: the tensor shapes in ``policy.safetensors``' header must be
    the network ``policy.json`` describes, of at most 4,000,000 parameters
    (``MAX_POLICY_PARAMETERS``), each file at most 32 MiB (``MAX_WEIGHTS_BYTES``)."""

    policy_class: PolicyClass
    """A key of ``resbench.baselines.methods.POLICY_LOADERS`` (``validate`` checks it)."""
    files: Annotated[list[ArtifactFile], Field(min_length=1, max_length=MAX_FILES)]
    """The files: ``policy.json``, other ``*.json`` configs, ``*.safetensors`` weights (and a
    residual-PPO policy's ``prior/policy.json``, ``prior/policy.safetensors``)."""

    @model_validator(mode="after")
    def _files(self) -> "Artifact":
        names = [f.name for f in self.files]
        if len(set(names)) != len(names):
            raise PydanticCustomError("artifact", "file names must be unique")
        if POLICY_SIDECAR not in names or POLICY_WEIGHTS not in names:
            raise PydanticCustomError("artifact", "an artifact holds policy.json and "
                                                  "policy.safetensors")
        prior = [n for n in names if n in PRIOR_FILES]
        if self.policy_class in PRIOR_CLASSES and len(prior) != len(PRIOR_FILES):
            raise PydanticCustomError("artifact", "a {cls} artifact holds its BC prior: "
                                                  "prior/policy.json and prior/policy.safetensors",
                                      {"cls": self.policy_class})
        if self.policy_class not in PRIOR_CLASSES and prior:
            raise PydanticCustomError("artifact", "only a residual-PPO policy's artifact holds a "
                                                  "prior/ folder; a {cls} policy's files are plain "
                                                  "files", {"cls": self.policy_class})
        return self


def seed_folder(seed: int) -> str:
    """The folder beside the submission that holds seed ``seed``'s policy files."""
    return f"seed-{seed}"


class SeedResult(_Model):
    """One root seed: its evaluation episodes, learning curve and (optionally) policy."""

    seed: RootSeed
    """Root seed in [0, 2³²)."""
    train_episodes: Count
    """Training budget (0 for fixed methods)."""
    success_rate: Rate
    """Success rate over ``episodes``: the seed's score."""
    episodes: Annotated[list[Episode], Field(min_length=1, max_length=MAX_EPISODES)]
    """The protocol's evaluation set, in order."""
    curve: Annotated[list[CurvePoint], Field(min_length=1, max_length=MAX_CURVE_POINTS)]
    """Learning curve; its last point is the score at the budget."""
    artifact: Artifact | None = None
    """This seed's saved policy, its files in the folder ``seed-<seed>/`` beside the submission
    (every seed has one, or none has)."""


class CodeRef(_Model):
    """The code that produced the records (``resbench.provenance.code_identity``)."""

    source_hash: SourceHash
    """Hash of the suite's source files."""
    git_commit: GitCommit | None = None
    """Commit, or null outside a git checkout."""
    git_dirty: StrictBool = False
    """Whether the tree had uncommitted changes."""


class TaskSpec(_Model):
    """The resolved task (``ResolvedCell.task``)."""

    id: TaskId
    """Versioned task id (equals ``task.id``)."""
    version: PositiveVersion
    """Task version (equals ``task.version``)."""
    spec: JsonObject
    """The registry's task spec (entry points, engines, summaries)."""
    config: JsonObject
    """The task config, defaults included."""


class MethodSpec(_Model):
    """The resolved method (``ResolvedCell.method``)."""

    name: MethodId
    """Registered method name (``promp`` is the board's baseline)."""
    entry_point: Annotated[StrictStr, StringConstraints(min_length=1, max_length=200),
                           _clean_text(False)]
    """``module:attr`` of the method (recorded, never imported by the leaderboard)."""
    learns: StrictBool
    """Whether the method trains (has a learning curve)."""
    config: JsonObject
    """The method config, defaults included."""


class ProtocolSpec(_Model):
    """The full protocol (``Protocol.to_dict``)."""

    name: ProtocolName
    """``resbench-eval/<version>``."""
    version: PositiveVersion
    """Protocol version."""
    eval_episodes: EpisodeCount
    """Evaluation episodes per seed."""
    curve_every: Annotated[StrictInt, Field(ge=1, lt=INDEX_LIMIT)]
    """Training episodes between curve points (K)."""
    curve_episodes: EpisodeCount
    """Episodes of the curve subset (the first ones of the evaluation set)."""


class ResolvedSpec(_Model):
    """The records' resolved spec; ``short_hash`` of it is ``task.spec_hash``."""

    task: TaskSpec
    """Task id, version, registry spec and config."""
    method: MethodSpec
    """The method as the records ran it."""
    protocol: ProtocolSpec
    """The full protocol."""
    backend: EngineName
    """Engine (equals ``backend.name``)."""
    train_episodes: Count
    """Training budget per seed."""


class Submission(_Model):
    """A leaderboard submission (module docstring)."""

    schema_version: Annotated[Literal["resbench.submission/2"], BeforeValidator(_current_format)]
    """Format of this file."""
    task: TaskRef
    """Task and spec hash."""
    protocol: ProtocolRef
    """Protocol summary (equals ``spec.protocol``'s fields)."""
    method: MethodInfo
    """Display name, description, links."""
    backend: Backend
    """Engine and its version."""
    seeds: Annotated[list[SeedResult], Field(min_length=MIN_SEEDS, max_length=MAX_SEEDS)]
    """Per root seed, sorted or not; each seed once."""
    versions: Annotated[dict[PackageName, Version | None], Field(max_length=MAX_VERSIONS)]
    """Package versions of the run (``code.versions`` of the records; null: not installed)."""
    code: CodeRef
    """Code identity of the records."""
    created: Annotated[AwareDatetime, BeforeValidator(_iso_text)]
    """When the submission was built (ISO 8601 with a time zone)."""
    spec: ResolvedSpec
    """The records' resolved spec (hashed into ``task.spec_hash``)."""

    @model_validator(mode="after")
    def _consistent(self) -> "Submission":
        problems = consistency_problems(self)
        if problems:
            shown = "; ".join(f"{p}: {m}" for p, m in problems[:5])
            more = f" (and {len(problems) - 5} more)" if len(problems) > 5 else ""
            raise PydanticCustomError("submission_inconsistent", "{summary}",
                                      {"summary": shown + more,
                                       "problems": [list(p) for p in problems]})
        return self

    def to_json_dict(self) -> dict:
        """The submission as JSON-ready data (field aliases, ISO dates)."""
        return self.model_dump(mode="json", by_alias=True)

    @property
    def scores(self) -> list[float]:
        """Per-seed success rates, in ``seeds`` order."""
        return [s.success_rate for s in self.seeds]

    @property
    def has_policies(self) -> bool:
        """Whether the submission carries every seed's policy (``verify`` can re-measure it)."""
        return all(s.artifact is not None for s in self.seeds)

    @property
    def policy_class(self) -> str | None:
        """The seeds' policy class, or ``None`` without policies."""
        return self.seeds[0].artifact.policy_class if self.has_policies else None


# ----------------------------------------------------------------------------- cross-field checks
SUCCESS_TOL = 1e-9
"""A success rate must equal its episodes' mean to this tolerance."""


def spec_hash(spec: ResolvedSpec) -> str:
    """The hash records use for their resolved spec."""
    return short_hash(spec.model_dump(mode="json", by_alias=True))


def consistency_problems(sub: Submission) -> list[tuple[str, str]]:
    """``(json_path, message)`` for each disagreement between fields (module docstring)."""
    out: list[tuple[str, str]] = []
    spec = sub.spec
    current = f"{PROTOCOL_NAME}/{PROTOCOL_VERSION}"
    if sub.protocol.name != current or sub.protocol.version != PROTOCOL_VERSION:
        out.append(("protocol.name", f"protocol {sub.protocol.name!r} version "
                    f"{sub.protocol.version}: this suite scores {current!r} only"))
    for field in ("name", "version", "eval_episodes"):
        if getattr(sub.protocol, field) != getattr(spec.protocol, field):
            out.append((f"protocol.{field}", f"{getattr(sub.protocol, field)!r} differs from "
                        f"spec.protocol.{field} = {getattr(spec.protocol, field)!r}"))
    if sub.task.id != spec.task.id or sub.task.version != spec.task.version:
        out.append(("task.id", f"task {sub.task.id} v{sub.task.version} differs from the spec's "
                    f"{spec.task.id} v{spec.task.version}"))
    actual = spec_hash(spec)
    if sub.task.spec_hash != actual:
        out.append(("task.spec_hash", f"{sub.task.spec_hash} is not the hash of spec ({actual}): "
                    f"the spec was edited or belongs to other records"))
    if sub.backend.name != spec.backend:
        out.append(("backend.name", f"{sub.backend.name!r} differs from spec.backend "
                    f"{spec.backend!r}"))
    try:
        protocol = Protocol(eval_episodes=spec.protocol.eval_episodes,
                            curve_every=spec.protocol.curve_every,
                            curve_episodes=spec.protocol.curve_episodes)
    except ProtocolError as e:
        out.append(("spec.protocol", str(e)))
        return out
    with_policy = [s.seed for s in sub.seeds if s.artifact is not None]
    if with_policy and len(with_policy) != len(sub.seeds):
        missing = [s.seed for s in sub.seeds if s.artifact is None]
        out.append(("seeds", f"seeds {with_policy} carry a policy and seeds {missing} do not: "
                    f"give every seed's policy (verify re-measures each) or none"))
    classes = sorted({s.artifact.policy_class for s in sub.seeds if s.artifact is not None})
    if len(classes) > 1:
        out.append(("seeds", f"the seeds' policies are of {len(classes)} classes "
                    f"({', '.join(classes)}); one configuration has one policy class"))
    seen: dict[int, int] = {}
    for i, s in enumerate(sub.seeds):
        where = f"seeds[{i}]"
        if s.seed in seen:
            out.append((f"{where}.seed", f"seed {s.seed} is listed twice (also "
                        f"seeds[{seen[s.seed]}])"))
        seen.setdefault(s.seed, i)
        out.extend(_seed_problems(where, s, protocol, spec.train_episodes))
    return out


def _seed_problems(where: str, s: SeedResult, protocol: Protocol,
                   budget: int) -> list[tuple[str, str]]:
    out = []
    if s.train_episodes != budget:
        out.append((f"{where}.train_episodes", f"{s.train_episodes} differs from the spec's "
                    f"budget {budget}"))
    expected = protocol.eval_seeds(s.seed)
    if len(s.episodes) != len(expected):
        out.append((f"{where}.episodes", f"{len(s.episodes)} episodes; the protocol's evaluation "
                    f"set of seed {s.seed} has {len(expected)}"))
    else:
        for j, (e, want) in enumerate(zip(s.episodes, expected)):
            if e.seed != want:
                out.append((f"{where}.episodes[{j}].seed", f"{e.seed} is not episode {j} of the "
                            f"evaluation set of seed {s.seed} ({want})"))
                break
    wins = sum(e.success for e in s.episodes)
    rate = wins / len(s.episodes)
    if abs(rate - s.success_rate) > SUCCESS_TOL:
        out.append((f"{where}.success_rate", f"{s.success_rate} but {wins} of {len(s.episodes)} "
                    f"episodes succeeded ({rate:.6g})"))
    xs = [c.train_episodes for c in s.curve]
    if any(b <= a for a, b in zip(xs, xs[1:])):
        out.append((f"{where}.curve", "train_episodes must increase along the curve"))
    last = s.curve[-1]
    n = len(s.curve) - 1
    if last.train_episodes != s.train_episodes or last.eval_episodes != len(s.episodes) or \
            abs(last.success_rate - s.success_rate) > SUCCESS_TOL:
        out.append((f"{where}.curve[{n}]", "the curve's last point must be the score: the full "
                    "evaluation set at the training budget, with the seed's success rate"))
    for k, c in enumerate(s.curve[:-1]):
        if c.eval_episodes != protocol.curve_episodes or c.train_episodes >= s.train_episodes:
            out.append((f"{where}.curve[{k}]", f"a point below the budget is evaluated on the "
                        f"protocol's {protocol.curve_episodes} curve episodes at fewer than "
                        f"{s.train_episodes} training episodes"))
            break
    return out


def export_schema(path: Path | str = SCHEMA_PATH) -> Path:
    """Write ``Submission.model_json_schema()`` to ``path`` (sorted keys, one trailing newline)."""
    from resbench.core.atomic import atomic_write
    text = json.dumps(Submission.model_json_schema(), indent=2, sort_keys=True,
                      ensure_ascii=False) + "\n"
    with atomic_write(path) as f:
        f.write(text)
    return Path(path)


if __name__ == "__main__":
    print(export_schema())
