"""The studies as data: each an object with its arms, budget, seeds and engines, the reference
study's numbers beside them (numbers, with their source), and the hooks where it departs from
the common runner and reporter.

A hook is a ``"module:function"`` entry point, imported only when it is used
(``resbench.core.entry_points``), so the catalogue imports no analysis code, and listing the
studies imports neither torch nor an engine. ``steps.py`` calls a study's hooks, or the common
steps where it has none.
"""

from __future__ import annotations

import difflib
from dataclasses import dataclass, field

DEFAULT_SEEDS = (0, 1, 2, 3, 4)
"""Seeds of a hand study by default: five (three could not rank study 6's arms: the paired
differences' spread made the smallest detectable difference 0.41–0.82 on three seeds)."""
STRONG_PRIOR_SEEDS = tuple(range(10))
"""Study 6 from the stronger prior, the headline question: ten seeds."""
DEFAULT_BUDGET_STEPS = 200_000


@dataclass(frozen=True)
class Source:
    """Where a published number is from."""

    paper: str
    """The publication (as the suite names it where it gives no citation)."""
    where: str
    """The place in it: a table, or the numbered study the paper reports."""


@dataclass(frozen=True)
class Published:
    """An arm's numbers in the reference study."""

    source: Source
    success: float | tuple[float, float] | None = None
    """Success rate (fraction), or its range (low, high) where the study reports one."""
    similarity: float | None = None
    """Trajectory similarity of the arm's demonstration subset. The study does not give its
    metric; ours, beside it, is ``resbench.tasks.demos.consistency.similarity``."""


@dataclass(frozen=True)
class Arm:
    """One row of a study: a method with overrides on a task, run for every seed."""

    label: str
    task: str
    method: str
    method_overrides: dict = field(default_factory=dict)
    published: Published | None = None
    """The reference study's numbers for this arm, where it reports any."""


@dataclass(frozen=True)
class Hooks:
    """Where a study departs from the common steps (``steps.py``): ``"module:function"``
    entry points, each called with ``(study, request)`` (a ``steps.StudyRequest``)."""

    analysis: str | None = None
    """A step before the cells (alone with ``--analysis-only``) that writes its files under
    ``OUT/NAME`` and returns its markdown."""
    analysis_about: str | None = None
    """What the analysis is, in a few words (``--analysis-only``'s refusal names it)."""
    run: str | None = None
    """Runs the study instead of ``steps.run_and_score`` (its cells, then their scores)."""
    table: str | None = None
    """Writes the study's outputs instead of ``steps.write_report``; returns ``(markdown,
    closing line or None)``."""
    eval_episodes: bool = False
    """The run and table hooks take ``--eval-episodes N`` (score on the first N of the
    protocol's held-out episodes: a quick check); other studies refuse it."""


class _Percent:
    """A published success rate in a finding's text: formats 100 × the fraction, a range as
    ``low–high``."""

    def __init__(self, value: float | tuple[float, float]):
        self.value = value

    def __format__(self, spec: str) -> str:
        if isinstance(self.value, tuple):
            return "–".join(format(100 * v, spec) for v in self.value)
        return format(100 * self.value, spec)


@dataclass(frozen=True)
class Study:
    """A named group of arms scored in one table per engine (or, with hooks, otherwise)."""

    name: str
    title: str
    arms: tuple[Arm, ...]
    finding: str
    """What the reference study reports, in words (also where it gives no numbers). Its numbers
    are written as fields filled from the arms' ``published`` (``published_finding``):
    ``{success[LABEL]:.1f}`` (the arm's success rate in percent; a range as low–high) and
    ``{similarity[LABEL]:.4f}``; other braces doubled."""
    baseline: str | None = None
    """Label of the arm the others are compared with (probability of improvement), same task."""
    seeds: tuple[int, ...] = DEFAULT_SEEDS
    budget_steps: int = DEFAULT_BUDGET_STEPS
    """Env steps of one run (train_episodes = ⌈budget / episode length⌉)."""
    train_episodes: int | None = None
    """A budget in training episodes instead (e.g. the block-insertion study's 50); then
    ``budget_steps`` is not used."""
    backends: tuple[str, ...] = ("pybullet", "sapien")
    """Engines the study runs on (one at a time, ``--backend``)."""
    per_engine: bool = True
    """A run is on one engine (``--backend``, required) and writes one table per engine. False:
    the study spans the engines (trained on each, scored on the other), ``--backend`` only
    limits the engines it trains on."""
    cells_of: str | None = None
    """The study whose records hold this one's training runs (trained there, so shared with it);
    None: its own, under ``OUT/NAME``. Such a study is left out of ``benchmark study list``,
    which lists the studies that run cells of their own."""
    hooks: Hooks = Hooks()

    def arm(self, label: str) -> Arm:
        for a in self.arms:
            if a.label == label:
                return a
        raise KeyError(label)

    @property
    def published_finding(self) -> str:
        """``finding`` with the arms' published numbers written in."""
        pub = [(a.label, a.published) for a in self.arms if a.published is not None]
        return self.finding.format(
            success={k: _Percent(p.success) for k, p in pub if p.success is not None},
            similarity={k: p.similarity for k, p in pub if p.similarity is not None})


# ----------------------------------------------------------------------------- the sources
UNCERTAINTY_STUDY = "the uncertainty-aware residual RL study"
"""The hand-task studies' reference (demonstration quality and the uncertainty terms; issue
"Residual PPO"): its studies 1 to 6."""
SEED_STUDY = "the seed study (object-centric residual RL on block insertion)"
"""The block-insertion study's reference (issue "block-insertion study")."""

# ----------------------------------------------------------------------------- the studies
_WOP = "write-on-paper-v1"
_BI = "block-insertion-v1"
# One 2,500-episode collection per engine (root seed 0's training seeds, the default DART noise),
# shared by every seed of the size / quality / fit studies.
_COLLECTION = {"demos": 2500, "dataset_seed": 0}
_POOL = {**_COLLECTION, "pool": 500}


def _noise_arms() -> tuple[Arm, ...]:
    src = Source(UNCERTAINTY_STUDY, "study 1")
    published = {"trigger-lever-v1": (0.361, 0.224, 0.124),
                 "test-tube-rack-v1": (0.248, 0.183, 0.038)}
    return tuple(Arm(f"{task.removesuffix('-v1')} noise {noise}", task, "residual-ppo",
                     {"prior": {"noise": noise, "labels": "executed", "subset": "all"}},
                     Published(src, success=pub))
                 for task, pubs in published.items()
                 for noise, pub in zip((0.005, 0.01, 0.02), pubs))


def _consistency_arms() -> tuple[Arm, ...]:
    src = Source(UNCERTAINTY_STUDY, "study 5")
    prior = {"consistency (reward) 50": {"subset": "consistency-reward", "subset_n": 50,
                                         "clusters": 200},
             "reward 10": {"subset": "highest", "subset_n": 10},
             "consistency 10": {"subset": "consistency", "subset_n": 10, "clusters": 40},
             "all 500": {"subset": "successful"}}
    published = {"consistency (reward) 50": Published(src, similarity=0.9152),
                 "reward 10": Published(src, similarity=0.9406),
                 "consistency 10": Published(src, success=0.738, similarity=0.9639),
                 "all 500": Published(src, success=0.681)}
    return tuple(Arm(label, _WOP, "residual-ppo", {"prior": {**_POOL, **p}},
                     published.get(label)) for label, p in prior.items())


def _bi(method: str, success: float | tuple[float, float]) -> Arm:
    return Arm(method, _BI, method,
               published=Published(Source(SEED_STUDY, "at 50 training episodes"), success))


_BLOCK_INSERTION = Study(
    "block-insertion", "Residual SAC with four gates on block insertion (the seed study)",
    (_bi("promp", 0.0), _bi("residual-always", (0.2, 0.3)), _bi("residual-distance-gate", 0.0),
     _bi("residual-variance-gate", (0.6, 0.8))),
    "at 50 training episodes: ProMP only {success[promp]:.0f} %, always-on residual "
    "{success[residual-always]:.0f} %, distance gate {success[residual-distance-gate]:.0f} %, "
    "variance gate {success[residual-variance-gate]:.0f} %", baseline="promp",
    seeds=(0, 1, 2, 3, 4), train_episodes=50,
    hooks=Hooks(table="resbench.studies.analyses.precision:table_hook"))

TRANSFER_METHODS = ("residual-variance-gate", "residual-distance-gate")
"""The gates whose policies are moved across engines (``benchmark study transfer``)."""

_T3 = Source(UNCERTAINTY_STUDY, "Table 3 (study 6)")

ROBUSTNESS_ARMS = (("block-insertion-v1", ("promp", "residual-always", "residual-distance-gate",
                                           "residual-variance-gate")),
                   (_WOP, ("bc-dart", "residual-ppo", "uncertainty-loss-ppo")))
"""The robustness study's policies: per task, the methods whose trained policies are scored
under the perturbations (``resbench.studies.perturbations``)."""


def _gate_arms() -> tuple[Arm, ...]:
    """The gate-sensitivity arms: the distance gate's radius 1 / 2 / 5 / 10 cm and the
    variance gate's ε 1 / 3 / 10 mm (5 cm and 3 mm are the defaults: the block-insertion
    study's own cells, shared with it)."""
    return (tuple(Arm(f"distance {r} cm", _BI, "residual-distance-gate",
                      {"gate_radius": r / 100}) for r in (1, 2, 5, 10))
            + tuple(Arm(f"variance {e} mm", _BI, "residual-variance-gate",
                        {"gate_eps": e / 1000}) for e in (1, 3, 10)))

STUDIES: dict[str, Study] = {s.name: s for s in (
    Study("noise", "Prior quality vs demonstration noise (study 1)", _noise_arms(),
          "success falls with the noise: trigger-lever {success[trigger-lever noise 0.005]:.1f}"
          " / {success[trigger-lever noise 0.01]:.1f} / {success[trigger-lever noise 0.02]:.1f}"
          " %, test-tube-rack {success[test-tube-rack noise 0.005]:.1f} / "
          "{success[test-tube-rack noise 0.01]:.1f} / {success[test-tube-rack noise 0.02]:.1f} %"
          " at noise 0.005 / 0.01 / 0.02"),
    Study("size", "Prior on 10 / 30 / 50 successful episodes of one 2,500-episode collection "
          "(study 2)",
          tuple(Arm(f"random {n}", _WOP, "residual-ppo",
                    {"prior": {**_COLLECTION, "subset": "random", "subset_n": n}})
                for n in (10, 30, 50)),
          "the prior on 10 episodes gives the best residual (no numbers in the text)",
          baseline="random 50"),
    Study("quality", "Highest / middle / lowest 50 by return vs a random 50 (study 3)",
          tuple(Arm(f"{how} 50", _WOP, "residual-ppo",
                    {"prior": {**_COLLECTION, "subset": how, "subset_n": 50}})
                for how in ("highest", "middle", "lowest", "random")),
          "highest ≈ lowest > middle > random (no numbers in the text)",
          baseline="random 50"),
    Study("fit", "Prior fit for 50 / 100 / 150 / 300 BC epochs on the highest 50 (study 4)",
          tuple(Arm(f"{e} epochs", _WOP, "residual-ppo",
                    {"prior": {**_COLLECTION, "subset": "highest", "subset_n": 50,
                               "bc": {"epochs": e}}})
                for e in (50, 100, 150, 300)),
          "better with more epochs, flat after about 150 (no numbers in the text)",
          baseline="50 epochs"),
    Study("consistency", "Priors on consistent subsets of 500 successful episodes (study 5)",
          _consistency_arms(),
          "consistency 10 gives the best residual; the best consistency prior "
          "{success[consistency 10]:.1f} % against {success[all 500]:.1f} % for the prior on "
          "all data; subset similarities {similarity[consistency (reward) 50]:.4f} (consistency "
          "(reward) 50) / {similarity[reward 10]:.4f} (reward 10) / "
          "{similarity[consistency 10]:.4f} (consistency 10)", baseline="all 500",
          hooks=Hooks(analysis="resbench.studies.analyses.consistency:analysis_hook",
                      analysis_about="its t-SNE analysis")),
    _BLOCK_INSERTION,
    Study("uncertainty", "Uncertainty-aware residual PPO (study 6, the study's Table 3)",
          (Arm("residual-ppo", _WOP, "residual-ppo", published=Published(_T3, 0.786)),
           Arm("uncertainty-loss-ppo", _WOP, "uncertainty-loss-ppo",
               published=Published(_T3, 0.836)),
           Arm("uncertainty-reward-ppo", _WOP, "uncertainty-reward-ppo",
               published=Published(_T3, 0.801))),
          "uncertainty-loss {success[uncertainty-loss-ppo]:.1f} % > uncertainty-reward "
          "{success[uncertainty-reward-ppo]:.1f} % > residual PPO {success[residual-ppo]:.1f} %",
          baseline="residual-ppo"),
    Study("uncertainty-strong", "Study 6 from a prior at the published level: the same three "
          "arms over BC on the 2,500-episode collection's successful pool episodes",
          tuple(Arm(label, _WOP, label, {"prior": {**_POOL, "subset": "successful"}},
                    published=Published(_T3, success))
                for label, success in (("residual-ppo", 0.786), ("uncertainty-loss-ppo", 0.836),
                                       ("uncertainty-reward-ppo", 0.801))),
          "uncertainty-loss {success[uncertainty-loss-ppo]:.1f} % > uncertainty-reward "
          "{success[uncertainty-reward-ppo]:.1f} % > residual PPO {success[residual-ppo]:.1f} % "
          "(study 6 asks it from a bc-dart prior that alone succeeds on 18–46 %; this study from "
          "study 5's 'all 500' prior)",
          baseline="residual-ppo", seeds=STRONG_PRIOR_SEEDS),
    Study("transfer", "The block-insertion gates across engines: trained on each, scored on the "
          "other", tuple(_BLOCK_INSERTION.arm(m) for m in TRANSFER_METHODS),
          "none to compare with (a check of the suite's own: each engine's score beside the "
          "other's)",
          seeds=_BLOCK_INSERTION.seeds, train_episodes=_BLOCK_INSERTION.train_episodes,
          per_engine=False, cells_of=_BLOCK_INSERTION.name,
          hooks=Hooks(run="resbench.studies.analyses.transfer:run_hook",
                      table="resbench.studies.analyses.transfer:table_hook")),
    Study("robustness", "Trained policies under model error: each scored, without retraining, "
          "on the protocol's held-out episodes under named perturbations",
          tuple(Arm(f"{task.removesuffix('-v1')}/{m}", task, m)
                for task, methods in ROBUSTNESS_ARMS for m in methods),
          "none to compare with (no benchmark in the field reports this side by side)",
          hooks=Hooks(run="resbench.studies.analyses.robustness:run_hook",
                      table="resbench.studies.analyses.robustness:table_hook",
                      eval_episodes=True)),
    Study("gate-sensitivity", "The block-insertion gates' thresholds: distance 1 / 2 / 5 / 10 "
          "cm, variance 1 / 3 / 10 mm", _gate_arms(),
          "the seed study uses 5 cm and 3 mm only (no sweep)",
          seeds=_BLOCK_INSERTION.seeds, train_episodes=_BLOCK_INSERTION.train_episodes,
          hooks=Hooks(table="resbench.studies.analyses.gate_sensitivity:table_hook")),
)}


ALL = ("noise", "size", "quality", "fit", "consistency", "uncertainty", "uncertainty-strong")
"""``benchmark study all``: the six hand studies and study 6 from the stronger prior, in this
order (the block-insertion studies have their own budget and tables)."""


def listed() -> list[Study]:
    """The studies that run cells of their own (``benchmark study list``), in order."""
    return [s for s in STUDIES.values() if s.cells_of is None]


def get_study(name: str) -> Study:
    if name not in STUDIES:
        names = [s.name for s in listed()]
        close = difflib.get_close_matches(name, names, n=2)
        hint = f" Did you mean {' or '.join(close)}?" if close else ""
        raise ValueError(f"unknown study {name!r}.{hint} Studies: {', '.join(names)}")
    return STUDIES[name]
