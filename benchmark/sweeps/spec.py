"""A sweep's spec: a grid of cells (task × method × backend × seed) and its TOML file::

    tasks = ["block-insertion"]                  # ids or aliases
    methods = ["promp", "residual-variance-gate"]
    backends = ["pybullet", "sapien"]
    seeds = [0, 1, 2]                            # or "0-4", the same forms as --seeds
    train_episodes = 50                          # learners' budget; fixed methods get 0

    [overrides.task]                             # optional, like --set task.FIELD=VALUE
    clearance = 0.003
    [overrides.method]
    learning_rate = 3e-4
    [overrides.protocol]
    eval_episodes = 50

Unknown keys are an error naming the valid ones; ``episodes`` (the old key) is refused with the
name of its replacement.
"""

from __future__ import annotations

import itertools
import json
import tomllib
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Callable

from resbench.args import UsageError, parse_seeds
from resbench.cell import Cell, check_sections
from resbench.core.config import ConfigError


class SweepError(UsageError):
    """A sweep spec is malformed, or a sweep cannot run as asked."""


def _str_tuple(name: str, value: object) -> tuple[str, ...]:
    if isinstance(value, str) or not isinstance(value, (list, tuple)) or not value:
        raise SweepError(f"{name} must be a non-empty list of names, e.g. {name} = [\"a\", \"b\"];"
                         f" got {value!r}")
    for v in value:
        if not isinstance(v, str) or not v:
            raise SweepError(f"{name} lists {v!r}; every entry must be a non-empty string")
    dup = sorted({v for v in value if list(value).count(v) > 1})
    if dup:
        raise SweepError(f"{name} lists {dup} more than once")
    return tuple(value)


@dataclass(frozen=True)
class SweepSpec:
    """A grid of cells: every task × method × backend × seed, with one training budget."""

    tasks: tuple[str, ...]
    """Task ids or aliases."""
    methods: tuple[str, ...]
    """Registered method names."""
    backends: tuple[str, ...]
    """Physics engines, e.g. ``("pybullet", "sapien")``."""
    seeds: tuple[int, ...]
    """Root seeds; one cell per seed."""
    train_episodes: int
    """Training budget of the learners (fixed methods' cells get 0)."""
    overrides: dict = field(default_factory=dict)
    """``{"task": {...}, "method": {...}, "protocol": {...}}``, applied to every cell."""

    def __post_init__(self) -> None:
        for name in ("tasks", "methods", "backends"):
            object.__setattr__(self, name, _str_tuple(name, getattr(self, name)))
        try:
            seeds = parse_seeds(list(self.seeds) if isinstance(self.seeds, (list, tuple))
                                else self.seeds, where="seeds")
        except UsageError as e:
            raise SweepError(str(e)) from None
        object.__setattr__(self, "seeds", tuple(seeds))
        te = self.train_episodes
        if isinstance(te, bool) or not isinstance(te, int) or te < 1:
            raise SweepError(f"train_episodes must be an integer >= 1 (the learners' budget), "
                             f"got {te!r}")
        try:
            check_sections(self.overrides)
        except ConfigError as e:
            raise SweepError(f"[overrides]: {e}") from None

    @classmethod
    def from_dict(cls, d: object) -> "SweepSpec":
        """Build a spec from a parsed TOML/JSON table; unknown keys are an error."""
        names = [f.name for f in fields(cls)]
        if not isinstance(d, dict):
            raise SweepError(f"a sweep spec is a table with keys {names}, got {type(d).__name__}")
        if "episodes" in d:
            raise SweepError("the sweep key 'episodes' is gone: use train_episodes (the "
                             "learners' budget); evaluation episodes are the protocol's, set "
                             "with [overrides.protocol] eval_episodes")
        extra = sorted(set(d) - set(names))
        if extra:
            raise SweepError(f"unknown sweep key(s) {extra}; valid keys: {names}")
        missing = [n for n in names if n != "overrides" and n not in d]
        if missing:
            raise SweepError(f"the sweep spec lacks {missing} (needs {names[:-1]}, optionally "
                             f"overrides)")
        return cls(**d)

    @classmethod
    def from_toml(cls, path: Path | str) -> "SweepSpec":
        """Read a sweep TOML file; errors name the file."""
        path = Path(path)
        try:
            d = tomllib.loads(path.read_text())
        except FileNotFoundError:
            raise SweepError(f"{path}: no such sweep file") from None
        except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as e:
            raise SweepError(f"{path}: not a readable TOML file ({' '.join(str(e).split())})") \
                from None
        try:
            return cls.from_dict(d)
        except SweepError as e:
            raise SweepError(f"{path}: {e}") from None


def expand(spec: SweepSpec, resolve_task: Callable[[str], str] = lambda t: t) -> list[Cell]:
    """The cells of ``spec`` (tasks, then methods, backends, seeds), all with the spec's budget
    (the sweep's resolver sets a fixed method's to 0). ``resolve_task`` maps aliases, so two
    names of one task give its cells once; an empty overrides section is dropped."""
    tasks = list(dict.fromkeys(resolve_task(t) for t in spec.tasks))
    overrides = {k: v for k, v in spec.overrides.items() if v}
    return [Cell(task=t, method=m, backend=b, seed=s, train_episodes=spec.train_episodes,
                 overrides=json.loads(json.dumps(overrides)))
            for t, m, b, s in itertools.product(tasks, spec.methods, spec.backends, spec.seeds)]
