"""Task registry, modelled on Gymnasium's ``envs/registration.py``.

- Ids are versioned, ``<name>-v<version>`` (one regex, ``TASK_ID_RE``); a bare ``<name>`` is an
  alias of the highest registered version.
- Entry points are ``"module:attr"`` strings, imported only when a task is made
  (``resbench.core.entry_points``), so listing the registry imports no physics engine.
- A failed lookup raises ``UnknownTaskError`` with close names (``difflib.get_close_matches``).
- ``TaskSpec`` round-trips through JSON (``to_json`` / ``from_json``).
"""

from __future__ import annotations

import difflib
import json
import re
from dataclasses import asdict, dataclass, field

from resbench.core.entry_points import load_entry_point

TASK_ID_RE = re.compile(r"^(?P<name>[a-z][a-z0-9]*(?:-[a-z0-9]+)*)-v(?P<version>[0-9]+)$")


class UnknownTaskError(KeyError):
    """No task of that id or alias is registered."""

    def __str__(self) -> str:  # KeyError would print the repr of its message
        return str(self.args[0])


class RegistrationError(ValueError):
    """A spec is malformed or its id is taken."""


@dataclass(frozen=True)
class TaskSpec:
    """Everything needed to build a task, JSON-serialisable."""

    id: str
    """Versioned id, ``<name>-v<version>``, e.g. ``block-insertion-v1``."""
    entry_point: str
    """``"module:attr"`` of the task class (a subclass of ``resbench.tasks.base.Task``)."""
    engines: tuple[str, ...]
    """Physics engines the task supports (names of ``resbench.tasks.sim.ENGINES``)."""
    summary: str
    """One line: what the robot must do."""
    action_summary: str
    """One line: action space, frame and rate."""
    observation_summary: str
    """One line: observation content and frame."""
    max_episode_steps: int
    """Policy steps per episode (the episode is truncated after this many)."""
    demos_entry_point: str = ""
    """``"module:attr"`` of the demonstration source ``f(config, n, seed) -> (n, T+1, 7)``."""
    teacher_entry_point: str = ""
    """``"module:attr"`` of the scripted-teacher factory ``f(task) -> Teacher`` (``task``: the
    env's ``Task`` instance; ``resbench.tasks.demos.teacher``) of a task that has one (the
    dexterous-hand tasks); empty if none. ``benchmark demos`` and the ``bc`` method collect the
    task's HDF5 datasets with it (``resbench.tasks.demos.collect``)."""
    config: dict = field(default_factory=dict)
    """Overrides of the task class's default config, applied by ``make_task``."""

    def __post_init__(self) -> None:
        if not TASK_ID_RE.match(self.id):
            raise RegistrationError(
                f"task id {self.id!r} must look like 'name-v1' (lowercase words joined by '-', "
                f"then -v and a version number)")
        if ":" not in self.entry_point:
            raise RegistrationError(f"entry point {self.entry_point!r} must be 'module:attr'")
        for name in ("demos_entry_point", "teacher_entry_point"):
            value = getattr(self, name)
            if value and ":" not in value:
                raise RegistrationError(f"{name} {value!r} of task {self.id} must be "
                                        f"'module:attr' (or empty)")
        object.__setattr__(self, "engines", tuple(self.engines))

    @property
    def name(self) -> str:
        return TASK_ID_RE.match(self.id)["name"]

    @property
    def version(self) -> int:
        return int(TASK_ID_RE.match(self.id)["version"])

    def to_dict(self) -> dict:
        """JSON-ready dict of the spec. An empty ``teacher_entry_point`` is left out (it is the
        default), so the resolved spec — and the spec hash of every record — of a task without
        a teacher is what it was before the field existed; ``from_json`` restores it."""
        d = asdict(self)
        d["engines"] = list(self.engines)
        if not d["teacher_entry_point"]:
            del d["teacher_entry_point"]
        return d

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), sort_keys=True)

    @staticmethod
    def from_json(text: str) -> "TaskSpec":
        d = json.loads(text)
        return TaskSpec(**d)

    def load_class(self) -> type:
        return load_entry_point(self.entry_point)


registry: dict[str, TaskSpec] = {}


def register(spec: TaskSpec) -> None:
    """Add ``spec``; an id that is already registered is an error."""
    if spec.id in registry:
        raise RegistrationError(f"task {spec.id!r} is already registered")
    registry[spec.id] = spec


def aliases() -> dict[str, str]:
    """``{name: latest versioned id}`` for every registered name."""
    latest: dict[str, TaskSpec] = {}
    for spec in registry.values():
        if spec.name not in latest or spec.version > latest[spec.name].version:
            latest[spec.name] = spec
    return {name: spec.id for name, spec in latest.items()}


def resolve(task_id: str) -> TaskSpec:
    """The spec of a versioned id or an alias; ``UnknownTaskError`` with suggestions otherwise."""
    if task_id in registry:
        return registry[task_id]
    al = aliases()
    if task_id in al:
        return registry[al[task_id]]
    names = sorted(set(registry) | set(al))
    close = difflib.get_close_matches(task_id, names, n=3, cutoff=0.5)
    hint = f" Did you mean {', '.join(repr(c) for c in close)}?" if close else ""
    raise UnknownTaskError(
        f"unknown task {task_id!r}.{hint} Registered tasks: {', '.join(names)} "
        f"(`benchmark list` shows them).")
