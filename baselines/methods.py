"""Method registry: named, documented configurations of the baselines.

Like the task registry, entry points are ``"module:attr"`` strings imported only when a method is
built, so ``benchmark list`` imports neither torch nor an engine. A spec's ``config`` holds the
overrides that make the named method out of its class's defaults (e.g. which gate).

Records store the entry point of the class that made them (``spec.method.entry_point``);
``load_method_class`` loads a stored one, reading an entry point from before the baselines were
grouped into packages through ``MOVED_ENTRY_POINTS``.
"""

from __future__ import annotations

import difflib
from dataclasses import dataclass, field

from resbench.core.config import apply_overrides
from resbench.core.entry_points import load_entry_point


class UnknownMethodError(KeyError):
    """No method of that name is registered."""

    def __str__(self) -> str:
        return str(self.args[0])


@dataclass(frozen=True)
class MethodSpec:
    """A registered method."""

    name: str
    """Name used on the command line, e.g. ``residual-variance-gate``."""
    entry_point: str
    """``"module:attr"`` of the ``Method`` subclass."""
    summary: str
    """One line: what the method does."""
    learns: bool
    """Whether the method trains (its cells then have a budget of ``train_episodes`` >= 1)."""
    config: dict = field(default_factory=dict)
    """Overrides of the class's default config that define this method."""

    def build_config(self, overrides: dict | None = None):
        """The method's full config: class defaults, then this spec's ``config``, then
        ``overrides`` (unknown fields and out-of-range values are a ``ConfigError``)."""
        cls = load_method_class(self.entry_point)
        cfg = apply_overrides(cls.config_class(), self.config, f"method {self.name}")
        return apply_overrides(cfg, overrides, f"method.{self.name}")

    def build(self, overrides: dict | None = None):
        """An instance of the method with ``build_config(overrides)``."""
        return load_method_class(self.entry_point)(self.build_config(overrides))


MOVED_ENTRY_POINTS: dict[str, str] = {
    "resbench.baselines.nominal:PrompMethod": "resbench.baselines.priors.nominal:PrompMethod",
    "resbench.baselines.bc_method:BcMethod": "resbench.baselines.priors.bc_method:BcMethod",
    "resbench.baselines.sac:ResidualSacMethod": "resbench.baselines.sac.method:ResidualSacMethod",
    "resbench.baselines.residual_ppo:ResidualPpoMethod":
        "resbench.baselines.ppo.method:ResidualPpoMethod",
}
"""Method entry points from before the baselines were grouped into packages (one module per
file under ``baselines/``), as records written then store them, mapped to where each class
lives now. Only the modules moved; the classes, their configs and their numbers are the same."""


def current_entry_point(entry_point: str) -> str:
    """``entry_point`` as it is named now: its ``MOVED_ENTRY_POINTS`` entry, or itself."""
    return MOVED_ENTRY_POINTS.get(entry_point, entry_point)


def load_method_class(entry_point: str) -> type:
    """The method class that ``entry_point`` (``"module:attr"``, e.g. a record's
    ``spec.method.entry_point``) names, through ``MOVED_ENTRY_POINTS`` if it is an old one."""
    return load_entry_point(current_entry_point(entry_point))


methods: dict[str, MethodSpec] = {}


def register_method(spec: MethodSpec) -> None:
    if spec.name in methods:
        raise ValueError(f"method {spec.name!r} is already registered")
    methods[spec.name] = spec


def resolve_method(name: str) -> MethodSpec:
    if name in methods:
        return methods[name]
    close = difflib.get_close_matches(name, sorted(methods), n=3, cutoff=0.5)
    hint = f" Did you mean {', '.join(repr(c) for c in close)}?" if close else ""
    raise UnknownMethodError(f"unknown method {name!r}.{hint} Registered methods: "
                             f"{', '.join(sorted(methods))} (`benchmark list` shows them).")


register_method(MethodSpec(
    name="promp",
    entry_point="resbench.baselines.priors.nominal:PrompMethod",
    summary="ProMP only: the object-centric ProMP's mean, conditioned on the start pose",
    learns=False,
))

# Residual SAC (resbench.baselines.sac): the same learner, three gates
# (resbench.baselines.residual.gates).
for _name, _gate, _where in (
        ("residual-always", "always", "at every step (β = 1)"),
        ("residual-distance-gate", "distance", "within 5 cm of the hole's mouth"),
        ("residual-variance-gate", "variance", "where the demonstrations' position std is <= 3 mm")):
    register_method(MethodSpec(
        name=_name,
        entry_point="resbench.baselines.sac.method:ResidualSacMethod",
        summary=f"ProMP + SAC residual acting {_where}",
        learns=True,
        config={"gate": _gate},
    ))

register_method(MethodSpec(
    name="bc",
    entry_point="resbench.baselines.priors.bc_method:BcMethod",
    summary="Behaviour cloning: an MLP fitted to the task's scripted-teacher demonstrations "
            "(tasks with a teacher)",
    learns=False,   # it learns from demonstrations, not env episodes: a budget of 0 episodes
))

register_method(MethodSpec(
    name="bc-dart",
    entry_point="resbench.baselines.priors.bc_method:BcMethod",
    summary="bc on demonstrations executed with 0.005 action noise, labelled with the teacher's "
            "noise-free actions (DART)",
    learns=False,
    config={"noise": 0.005, "labels": "teacher", "subset": "all"},  # = priors.bc_method.DART_PRIOR
))

# Residual PPO over the BC prior (resbench.baselines.ppo). Budget: env steps =
# train_episodes × the task's max_episode_steps (trigger-lever, 60 steps: --train-episodes 3334
# ≈ 200k steps). λ and α as measured on write-on-paper SAPIEN seeds 100-101 (not a study's), 50k
# env steps a run, with training episodes ending where they can no longer succeed
# (results/README.md): λ = 10, the largest of 10 / 100 that keeps the training success (38.5 /
# 38.2 % against 40.7 / 33.3 % at λ = 0; λ = 100 collapses seed 100 to 16.5 %, 0 % held out);
# α = 1, the best of 1 / 3 / 10 on seed 100 (training success 46.3 / 35.8 / 20.6 %; α = 10
# collapses it: 5 % held out).
for _name, _config, _what in (
        ("residual-ppo", {}, "BC prior + PPO residual (rsl-rl-lib); budget = train_episodes × "
                             "episode length env steps"),
        ("uncertainty-loss-ppo", {"uncertainty_loss_coef": 10.0},
         "residual-ppo, loss − λ E[σ(s) ‖μ_res(s)‖] (σ: wrist distance to the prior's demos)"),
        ("uncertainty-reward-ppo", {"uncertainty_reward_coef": 1.0},
         "residual-ppo, reward + α σ(s) ‖a_res‖ (σ: wrist distance to the prior's demos)")):
    register_method(MethodSpec(
        name=_name,
        entry_point="resbench.baselines.ppo.method:ResidualPpoMethod",
        summary=_what,
        learns=True,
        config=_config,
    ))

#: Policy classes that ``benchmark eval --policy DIR`` (and the leaderboard) may load from a
#: saved checkpoint: name -> ``"module:attr"`` of ``load_policy(dir, demos, max_episode_steps)
#: -> (policy, identity)``. A checkpoint naming a class not listed here is refused.
POLICY_LOADERS: dict[str, str] = {
    "residual-sac": "resbench.baselines.sac.checkpoint:load_policy",
    "bc": "resbench.baselines.priors.bc_method:load_policy",
    "residual-ppo": "resbench.baselines.ppo.checkpoint:load_policy",
}
