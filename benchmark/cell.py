"""Cells: what a user asks for (``Cell``) and what will actually run (``ResolvedCell``).

A ``Cell`` is a request — task name, method name, engine, root seed, training budget and the
user's overrides — and names where its record lives (``Cell.key``). ``resolve_cell`` turns it,
once, into a ``ResolvedCell``: the fully resolved task spec and config, method config and
protocol, defaults included, as plain JSON data. The runner builds the env and the method from
that data only, the record stores it, and its hash (``spec_hash``) is what a record is compared
by: when a default changes, the same request resolves to another spec, and the record made under
the old default is stale (``resbench.results.records.record_status``).
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import asdict, dataclass, field

from resbench.protocol import Protocol, ProtocolError, check_root_seed
from resbench.results.hashing import short_hash
from resbench.core.config import ConfigError, apply_overrides, to_dict

OVERRIDE_SECTIONS = ("task", "method", "protocol")
"""Sections of ``--set SECTION.FIELD=VALUE`` and of a sweep's ``[overrides.SECTION]``."""


CODE_LOCATIONS = ("entry_point", "demos_entry_point", "teacher_entry_point")
"""Fields of a resolved spec that say where code lives, not what it computes: a refactor that
moves a module changes them and no number (the code's numbers are judged by the record's code
identity and fingerprint, ``resbench.results.fingerprint``)."""


NEUTRAL_TASK_FIELDS = {"sapien_solver_iterations": 0, "pybullet_solver_iterations": 0,
                       "object_position_noise": 0.0, "finger_drive_scale": 1.0}
"""Task-config fields added after records were made, at the value that reproduces what those
records ran (0 solver iterations: the engine's default, SAPIEN 20, PyBullet 50; no observation
noise; the hand's own finger-drive gains — as every record made before the fields existed): at
that value a field is left out of the spec identity, so records without it keep theirs; at any
other value it is part of it. (Whether the default really reproduces the old numbers is what
the records' fingerprints check.)"""


NEUTRAL_METHOD_FIELDS = {"residual_warmup_steps": 0}
"""Method-config fields added after records were made, at the value that reproduces what
those records ran (residual PPO's ``residual_warmup_steps`` 0: no warm-up), left out of the
spec identity as ``NEUTRAL_TASK_FIELDS`` are."""


def spec_identity(spec: dict) -> str:
    """Hash of a resolved ``spec`` without its code locations (``CODE_LOCATIONS``, in the
    task's spec and the method block) and without task- and method-config fields at their
    neutral value (``NEUTRAL_TASK_FIELDS``, ``NEUTRAL_METHOD_FIELDS``): two records of one identity ran the same task config, method
    config, protocol, engine and budget, wherever the modules that ran them lived."""
    def strip(block: object) -> object:
        if not isinstance(block, dict):
            return block
        return {k: v for k, v in block.items() if k not in CODE_LOCATIONS}
    task = spec.get("task")
    if isinstance(task, dict):
        config = task.get("config")
        if isinstance(config, dict):
            config = {k: v for k, v in config.items()
                      if not (k in NEUTRAL_TASK_FIELDS and v == NEUTRAL_TASK_FIELDS[k])}
        task = {**task, "spec": strip(task.get("spec")), "config": config}
    method = strip(spec.get("method"))
    if isinstance(method, dict) and isinstance(method.get("config"), dict):
        method = {**method, "config": {
            k: v for k, v in method["config"].items()
            if not (k in NEUTRAL_METHOD_FIELDS and v == NEUTRAL_METHOD_FIELDS[k])}}
    return short_hash({**spec, "task": task, "method": method})


class CellError(ValueError):
    """A cell names something unknown or holds a value out of range."""


@dataclass(frozen=True)
class Cell:
    """One unit of work as requested: a method trained and evaluated on a task, one engine, one
    seed."""

    task: str
    """Canonical versioned task id, e.g. ``block-insertion-v1`` (``resolve_cell`` resolves
    aliases)."""
    method: str
    """Registered method name, e.g. ``promp``."""
    backend: str
    """Physics engine: ``pybullet`` or ``sapien``."""
    seed: int
    """Root seed: training resets, the evaluation set and the method's randomness derive from it."""
    train_episodes: int = 0
    """Training budget in episodes (0 for fixed methods, which ``resolve_cell`` enforces)."""
    overrides: dict = field(default_factory=dict)
    """``{"task": {...}, "method": {...}, "protocol": {...}}`` as the user gave them."""

    @property
    def key_hash(self) -> str:
        """Hash of the request without the seed: the cells of one configuration share it."""
        d = asdict(self)
        d.pop("seed")
        return short_hash(d)

    @property
    def key(self) -> str:
        """``<task>/<method>/<backend>/seed<k>-<key_hash>``: the record's path under ``--out``."""
        return f"{self.task}/{self.method}/{self.backend}/seed{self.seed}-{self.key_hash}"

    def to_dict(self) -> dict:
        d = asdict(self)
        d["key_hash"] = self.key_hash
        return d

    @staticmethod
    def from_dict(d: object) -> "Cell":
        """Rebuild a cell from ``to_dict`` output; ``CellError`` says what is malformed."""
        types = {"task": str, "method": str, "backend": str, "seed": int,
                 "train_episodes": int, "overrides": dict}
        if not isinstance(d, dict):
            raise CellError(f"a cell is a JSON object, got {type(d).__name__}")
        extra = set(d) - set(types) - {"key_hash"}
        if extra:
            raise CellError(f"unknown cell fields {sorted(extra)}; expected {sorted(types)}")
        missing = set(types) - set(d)
        if missing:
            raise CellError(f"cell lacks fields {sorted(missing)}")
        for k, t in types.items():
            if not isinstance(d[k], t) or isinstance(d[k], bool):
                raise CellError(f"cell field {k!r} must be {t.__name__}, got {d[k]!r}")
        cell = Cell(**{k: d[k] for k in types})
        if "key_hash" in d and d["key_hash"] != cell.key_hash:
            raise CellError(f"cell key_hash {d['key_hash']} does not match its contents "
                            f"({cell.key_hash}): the record was edited")
        return cell


@dataclass(frozen=True)
class ResolvedCell:
    """A cell with everything resolved to plain data: what the runner builds and what a record
    stores. Build one with ``resolve_cell``; ``from_dict`` checks the stored hash."""

    cell: Cell
    """The request."""
    task: dict
    """``{"id", "version", "spec": TaskSpec.to_dict(), "config": full task config}``."""
    method: dict
    """``{"name", "entry_point", "learns", "config": full method config}``."""
    protocol: dict
    """``Protocol.to_dict()``: name, version and settings."""

    @property
    def spec(self) -> dict:
        """Everything that determines the result except the root seed (and the code)."""
        return {"task": self.task, "method": self.method, "protocol": self.protocol,
                "backend": self.cell.backend, "train_episodes": self.cell.train_episodes}

    @property
    def spec_hash(self) -> str:
        """Hash of ``spec`` as stored (code locations included): a record's integrity check."""
        return short_hash(self.spec)

    @property
    def spec_id(self) -> str:
        """Hash of what the run *is* (``spec_identity``): what records are compared by."""
        return spec_identity(self.spec)

    @property
    def protocol_obj(self) -> Protocol:
        p = {k: v for k, v in self.protocol.items() if k not in ("name", "version")}
        return Protocol(**p)

    def to_dict(self) -> dict:
        return {"cell": self.cell.to_dict(), "spec": self.spec, "spec_hash": self.spec_hash}

    @staticmethod
    def from_dict(d: dict) -> "ResolvedCell":
        try:
            cell = Cell.from_dict(d["cell"])
            s = d["spec"]
            rc = ResolvedCell(cell=cell, task=s["task"], method=s["method"],
                              protocol=s["protocol"])
        except (KeyError, TypeError) as e:
            raise CellError(f"malformed resolved cell: missing or wrong {e}") from None
        if s.get("backend") != cell.backend or s.get("train_episodes") != cell.train_episodes:
            raise CellError("resolved spec's backend/train_episodes disagree with its cell")
        if d.get("spec_hash") not in (None, rc.spec_hash):
            raise CellError(f"spec_hash {d['spec_hash']} does not match the spec "
                            f"({rc.spec_hash}): the record was edited")
        return rc


def check_sections(overrides: object) -> dict:
    """``overrides`` without empty sections, if it is a table of known sections of plain JSON
    values; else ``ConfigError`` saying what is wrong."""
    if not isinstance(overrides, dict):
        raise ConfigError(f"overrides must be a table of sections {OVERRIDE_SECTIONS}, "
                          f"got {overrides!r}")
    unknown = sorted(set(overrides) - set(OVERRIDE_SECTIONS))
    if unknown:
        raise ConfigError(f"unknown override section(s) {unknown}; use "
                          f"{', '.join(OVERRIDE_SECTIONS)} (e.g. task.clearance=0.003)")
    for k, v in overrides.items():
        if not isinstance(v, dict):
            raise ConfigError(f"overrides.{k} must be a table of fields, got {v!r}")
    try:
        json.dumps(overrides, allow_nan=False)
    except (TypeError, ValueError) as e:
        raise ConfigError(f"overrides must be plain JSON values (no NaN/inf): {e}") from None
    return {k: v for k, v in overrides.items() if v}


def resolve_protocol(overrides: dict | None) -> Protocol:
    """The protocol with ``overrides`` applied; ``ConfigError`` names a bad field."""
    try:
        return apply_overrides(Protocol(), overrides or {}, "protocol")
    except ProtocolError as e:
        raise ConfigError(str(e)) from None


def check_placement(spec, backend: str, seed: object) -> None:
    """That ``backend`` is an engine the task ``spec`` supports and ``seed`` a valid root seed
    (``UnknownEngineError`` / ``CellError`` otherwise)."""
    from resbench.tasks.sim import UnknownEngineError, check_engine_name
    check_engine_name(backend)
    if backend not in spec.engines:
        raise UnknownEngineError(f"task {spec.id} does not support engine {backend!r}; it "
                                 f"supports {', '.join(spec.engines)}")
    try:
        check_root_seed(seed)
    except ProtocolError as e:
        raise CellError(str(e)) from None


def resolved_task(spec, overrides: dict | None) -> dict:
    """The resolved task block of a cell: ``{"id", "version", "spec", "config"}`` with the
    task's full config (class defaults, the spec's config, then ``overrides``)."""
    from resbench.tasks.env import make_task
    _, task = make_task(spec.id, overrides)
    return {"id": spec.id, "version": spec.version, "spec": spec.to_dict(),
            "config": to_dict(task.config)}


def resolve_cell(cell: Cell, fixed_budget_zero: bool = False) -> ResolvedCell:
    """Validate ``cell`` and resolve it, once, into a ``ResolvedCell`` (no engine is built).

    Raises ``UnknownTaskError``, ``UnknownMethodError``, ``UnknownEngineError``, ``ConfigError``
    or ``CellError``, each saying what was wrong and what is accepted. Aliases become the
    versioned id; a fixed method's budget must be 0 (with ``fixed_budget_zero``, as in a sweep
    that mixes fixed methods and learners, it is set to 0) and a learner's at least 1.
    """
    from resbench.baselines.methods import resolve_method
    from resbench.tasks.registry import resolve

    spec = resolve(cell.task)
    mspec = resolve_method(cell.method)
    check_placement(spec, cell.backend, cell.seed)
    tb = cell.train_episodes
    if isinstance(tb, bool) or not isinstance(tb, int) or tb < 0:
        raise CellError(f"train_episodes = {tb!r}: must be an integer >= 0")
    if not mspec.learns and fixed_budget_zero:
        tb = 0
    if not mspec.learns and tb != 0:
        raise CellError(f"method {mspec.name} does not train; its budget is 0 training episodes "
                        f"(got train_episodes = {tb}); leave --train-episodes out for it")
    if mspec.learns and tb < 1:
        raise CellError(f"method {mspec.name} learns: give it a budget, --train-episodes N with "
                        f"N >= 1 (got {tb})")
    overrides = check_sections(cell.overrides)
    task = resolved_task(spec, overrides.get("task"))
    method_cfg = mspec.build_config(overrides.get("method"))
    protocol = resolve_protocol(overrides.get("protocol"))
    cell = dataclasses.replace(cell, task=spec.id, train_episodes=tb, overrides=overrides)
    return ResolvedCell(
        cell=cell,
        task=task,
        method={"name": mspec.name, "entry_point": mspec.entry_point, "learns": mspec.learns,
                "config": to_dict(method_cfg)},
        protocol=protocol.to_dict())
