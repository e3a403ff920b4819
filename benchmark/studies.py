"""Studies: named groups of sweeps whose records make one scored table and one figure, with the
published numbers beside ours.

``benchmark study NAME --backend B`` runs every arm of study ``NAME`` on engine ``B`` (each arm
a sweep: one (task, method, method overrides) × the study's seeds; all arms' cells share one
resumable pool, local or Ray, seed by seed), then writes ``OUT/NAME/table-B.{md,json,csv}`` and
``OUT/NAME/NAME-B.png``. Every study states its budget (env steps per run, seeds) and the run
records its wall time (``OUT/NAME/timing-B.json``). ``--budget-steps`` / ``--seeds`` run a
smaller version (the table says which budget its records had).

**Score.** A residual-PPO run's score is the study's: the success rate averaged over the **last
three checkpoints**, each on the protocol's whole 50-episode evaluation set of its seed
(``score_checkpoints``, run after the sweeps and by ``--score-checkpoints``; training itself
scores them on the 10-episode curve subset, ``Trained.extra["score_last_checkpoints"]``, which
the table falls back to, and says so, where the checkpoints are not scored yet); the table also
gives the final policy's success on the whole evaluation set.
Across seeds: IQM with a stratified-bootstrap 95 % CI, mean ± std, and, against the study's
baseline arm on the same task, the probability of improvement with its CI (``results.stats``).

The studies of the uncertainty-aware residual RL study (demonstration quality and the
uncertainty terms; issue "Residual PPO"), on the hand tasks:

=============  ==================================================================================
name           arms (residual PPO on a BC prior; ``prior`` overrides of ``residual-ppo``)
=============  ==================================================================================
noise          trigger-lever and test-tube-rack, priors on demonstrations at noise 0.005 / 0.01 /
               0.02 (BC on the executed, noisy actions of 50 episodes)
size           write-on-paper, priors on 10 / 30 / 50 successful episodes drawn uniformly from one
               2,500-episode collection (the collection of root seed 0, shared by every seed)
quality        write-on-paper, the 50 episodes of highest / middle / lowest return vs a random 50
fit            write-on-paper, priors fit for 50 / 100 / 150 / 300 BC epochs on the highest 50
consistency    write-on-paper, priors on subsets of the first 500 successful episodes of the
               collection: the most alike 10 of one k-means cluster (k = 40) of their t-SNE map,
               the best clusters by mean return (k = 200) up to 50, the 10 of highest return,
               and all 500 (``resbench.tasks.demos.consistency``; ``consistency_analysis``
               writes the t-SNE figure and each subset's mean return and similarity)
uncertainty    write-on-paper: residual-ppo vs uncertainty-loss-ppo vs uncertainty-reward-ppo
=============  ==================================================================================

And the object-centric residual RL study of block insertion (issue "block-insertion study"):
``block-insertion`` (promp and residual SAC always on / distance gate / variance gate, 5 seeds ×
50 training episodes, the seed study's numbers beside ours), and ``benchmark study transfer``:
the two gates trained on each engine (the block-insertion study's own cells, shared) and scored
on the other with ``benchmark eval``'s machinery, a 2×2 table (train engine × eval engine) per
method.

Records of a study live under ``OUT/NAME/`` (one sweep per group of arms that share a task and
overrides, all run in one pool; arms are told apart by method and overrides), so a study
resumes where it stopped and two studies never mix their records.

**Cells shared between studies.** Some arms of different studies are the same run: quality's
"random 50" is size's, and fit's "150 epochs" (BC's default) is quality's "highest 50" — other
requests, one resolved spec. A cell that has no record in its study yet, and whose resolved spec
(``spec_hash``) and seed match a current ok record of another study under the same ``OUT``, is
not trained again: that record is copied into the study with this study's request as its
``cell`` and ``extra.shared_from`` naming the source (``share_identical_cells``), and
``score_checkpoints`` takes its checkpoint scores from the source study's scores where they are
there (so the checkpoints need not be on this machine any more). Records of other code are
shared only with ``--reuse-stale``, the sweep's rule.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from resbench.results import stats
from resbench.results.tables import _f, load_cells
from resbench.core.atomic import atomic_write

DEFAULT_SEEDS = (0, 1, 2)
DEFAULT_BUDGET_STEPS = 200_000


@dataclass(frozen=True)
class Arm:
    """One row of a study: a method with overrides on a task, run for every seed."""

    label: str
    task: str
    method: str
    method_overrides: dict = field(default_factory=dict)
    published: float | tuple[float, float] | None = None
    """The reference study's success rate (fraction) for this arm, or its range (low, high),
    where it reports one."""


@dataclass(frozen=True)
class Study:
    name: str
    title: str
    arms: tuple[Arm, ...]
    published_finding: str
    """What the reference study reports, in words (also where it gives no numbers)."""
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

    def arm(self, label: str) -> Arm:
        for a in self.arms:
            if a.label == label:
                return a
        raise KeyError(label)


# ----------------------------------------------------------------------------- the studies
_WOP = "write-on-paper-v1"
_BI = "block-insertion-v1"
# One 2,500-episode collection per engine (root seed 0's training seeds, the default DART noise),
# shared by every seed of the size / quality / fit studies.
_COLLECTION = {"demos": 2500, "dataset_seed": 0}


def _noise_arms() -> tuple[Arm, ...]:
    published = {"trigger-lever-v1": (0.361, 0.224, 0.124),
                 "test-tube-rack-v1": (0.248, 0.183, 0.038)}
    return tuple(Arm(f"{task.removesuffix('-v1')} noise {noise}", task, "residual-ppo",
                     {"prior": {"noise": noise, "labels": "executed", "subset": "all"}}, pub)
                 for task, pubs in published.items()
                 for noise, pub in zip((0.005, 0.01, 0.02), pubs))


_POOL = {**_COLLECTION, "pool": 500}
CONSISTENCY_PUBLISHED_SIMILARITY = {"consistency (reward) 50": 0.9152, "reward 10": 0.9406,
                                    "consistency 10": 0.9639}
"""The reference study's trajectory similarity of its subsets (its metric is not given; ours
is ``resbench.tasks.demos.consistency.similarity``)."""


def _consistency_arms() -> tuple[Arm, ...]:
    prior = {"consistency (reward) 50": {"subset": "consistency-reward", "subset_n": 50,
                                         "clusters": 200},
             "reward 10": {"subset": "highest", "subset_n": 10},
             "consistency 10": {"subset": "consistency", "subset_n": 10, "clusters": 40},
             "all 500": {"subset": "successful"}}
    published = {"consistency 10": 0.738, "all 500": 0.681}
    return tuple(Arm(label, _WOP, "residual-ppo", {"prior": {**_POOL, **p}},
                     published.get(label)) for label, p in prior.items())


STUDIES: dict[str, Study] = {s.name: s for s in (
    Study("noise", "Prior quality vs demonstration noise (study 1)", _noise_arms(),
          "success falls with the noise: trigger-lever 36.1 / 22.4 / 12.4 %, test-tube-rack "
          "24.8 / 18.3 / 3.8 % at noise 0.005 / 0.01 / 0.02"),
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
          "consistency 10 gives the best residual; the best consistency prior 73.8 % against "
          "68.1 % for the prior on all data; subset similarities 0.9152 (consistency (reward) "
          "50) / 0.9406 (reward 10) / 0.9639 (consistency 10)", baseline="all 500"),
    Study("block-insertion", "Residual SAC with four gates on block insertion (the seed study)",
          (Arm("promp", _BI, "promp", published=0.0),
           Arm("residual-always", _BI, "residual-always", published=(0.2, 0.3)),
           Arm("residual-distance-gate", _BI, "residual-distance-gate", published=0.0),
           Arm("residual-variance-gate", _BI, "residual-variance-gate", published=(0.6, 0.8))),
          "at 50 training episodes: ProMP only 0 %, always-on residual 20–30 %, distance gate "
          "0 %, variance gate 60–80 %", baseline="promp", seeds=(0, 1, 2, 3, 4),
          train_episodes=50),
    Study("uncertainty", "Uncertainty-aware residual PPO (study 6, the study's Table 3)",
          (Arm("residual-ppo", _WOP, "residual-ppo", published=0.786),
           Arm("uncertainty-loss-ppo", _WOP, "uncertainty-loss-ppo", published=0.836),
           Arm("uncertainty-reward-ppo", _WOP, "uncertainty-reward-ppo", published=0.801)),
          "uncertainty-loss 83.6 % > uncertainty-reward 80.1 % > residual PPO 78.6 %",
          baseline="residual-ppo"),
)}


def get_study(name: str) -> Study:
    if name not in STUDIES:
        import difflib
        close = difflib.get_close_matches(name, list(STUDIES), n=2)
        hint = f" Did you mean {' or '.join(close)}?" if close else ""
        raise ValueError(f"unknown study {name!r}.{hint} Studies: {', '.join(STUDIES)}")
    return STUDIES[name]


# ----------------------------------------------------------------------------- running
def _episode_steps(task: str) -> int:
    from resbench.tasks.env import make_task
    return make_task(task)[1].max_episode_steps


def run_budget_steps(study: Study, budget_steps: int | None) -> int | None:
    """Env steps per run asked for (``budget_steps``, else the study's); None when the study's
    budget is in training episodes and no steps were asked for."""
    if budget_steps is not None:
        return int(budget_steps)
    return None if study.train_episodes is not None else study.budget_steps


def _train_episodes(study: Study, task: str, budget_steps: int | None,
                    episode_steps: Callable[[str], int]) -> int:
    budget = run_budget_steps(study, budget_steps)
    if budget is None:
        return study.train_episodes
    return math.ceil(budget / episode_steps(task))


def study_sweeps(study: Study, backend: str, seeds: Sequence[int],
                 budget_steps: int | None = None,
                 episode_steps: Callable[[str], int] = _episode_steps) -> list:
    """The sweeps of ``study`` on ``backend``: arms with the same task and overrides share one
    sweep (its methods run in one pool), in the order of their first arm."""
    from resbench.sweeps.spec import SweepSpec

    groups: dict[tuple, list[Arm]] = {}
    for arm in study.arms:
        groups.setdefault((arm.task, json.dumps(arm.method_overrides, sort_keys=True)),
                          []).append(arm)
    out = []
    for (task, overrides), arms in groups.items():
        d = {"tasks": [task], "methods": [a.method for a in arms], "backends": [backend],
             "seeds": list(seeds),
             "train_episodes": _train_episodes(study, task, budget_steps, episode_steps)}
        if json.loads(overrides):
            d["overrides"] = {"method": json.loads(overrides)}
        out.append(([a.label for a in arms], SweepSpec.from_dict(d)))
    return out


def run_study(study: Study, backend: str, out: Path | str, executor, *,
              seeds: Sequence[int] | None = None, budget_steps: int | None = None,
              reuse_stale: bool = False, progress=None, cell_fn: str | None = None,
              resolver=None, resolve_task: Callable[[str], str] | None = None,
              episode_steps: Callable[[str], int] = _episode_steps,
              write_timing: bool = True) -> dict:
    """Run every arm's cells (resumable) into ``out/NAME/``, all arms in one pool, seed by seed;
    returns the timing, also written to ``out/NAME/timing-BACKEND.json``. Cells that fail get
    failed records (the sweep's rule); the table leaves them out and says so."""
    from resbench.sweeps.plan import resolve_all, sweep_resolver
    from resbench.sweeps.run import run_cells

    seeds = tuple(study.seeds if seeds is None else seeds)
    root = Path(out) / study.name
    kw = {} if cell_fn is None else {"cell_fn": cell_fn}
    if resolve_task is None:
        from resbench.tasks.registry import resolve
        resolve_task = lambda t: resolve(t).id  # noqa: E731
    timing = {"study": study.name, "backend": backend, "seeds": list(seeds),
              "budget_steps": run_budget_steps(study, budget_steps), "sweeps": []}
    t_all = time.perf_counter()
    cells = []
    for labels, spec in study_sweeps(study, backend, seeds, budget_steps, episode_steps):
        resolved = resolve_all(spec, resolver or sweep_resolver, resolve_task)
        cells += resolved
        timing["sweeps"].append({"arms": labels, "cells": len(resolved),
                                 "train_episodes": spec.train_episodes})
    # One pool for every arm: the workers stay busy across arms. The learners run seed by seed
    # (an interrupted study has their whole seeds first), then every fixed method's cells,
    # which only score: the study ends on short cells, so a worker that runs out of cells
    # idles for a fraction of a fixed method's score, not of a learner's run. Block insertion
    # (list scheduling of the 20 measured cell times of the sampled-action study on 2
    # workers): 31.5 / 26.3 min with each seed's promp first, 31.0 / 25.8 with it last in its
    # seed, 30.2 / 25.4 with all promp cells last (PyBullet / SAPIEN; the cells' work / 2:
    # 30.2 / 25.3).
    cells.sort(key=lambda rc: (not rc.method["learns"], rc.cell.seed))
    shared = share_identical_cells(cells, root, Path(out), reuse_stale=reuse_stale,
                                   progress=progress)
    res = run_cells(cells, root, executor, progress=progress, reuse_stale=reuse_stale,
                    checkpoints=True, **kw)
    timing.update(cells=res.cells, ran=res.ran, skipped=res.skipped, failed=res.n_failed,
                  shared=shared)
    timing["wall_s"] = time.perf_counter() - t_all
    timing["workers"] = getattr(executor, "workers", None)
    if write_timing:      # the whole study's timing; a partial run (transfer) keeps its own
        root.mkdir(parents=True, exist_ok=True)
        with atomic_write(root / f"timing-{backend}.json") as f:
            json.dump(timing, f, indent=1)
    return timing


def share_identical_cells(cells: Sequence, root: Path, out: Path, *, reuse_stale: bool = False,
                          progress=None) -> list[dict]:
    """Copy into the study's records (``root``) the record of every cell of ``cells`` that has
    none there yet but is already a current ok record of another study under ``out``: same
    resolved spec (``spec_hash``: task, method and its whole config, protocol, engine, budget)
    and seed, and the same code (any code with ``reuse_stale``). The copy carries this study's
    request as its ``cell`` and ``extra.shared_from`` = ``{"study", "record", "cell"}`` (the
    source's directory, path and request); it is written atomically under the sweep's lock.
    Returns one ``{"cell", "from"}`` per shared record."""
    from resbench.provenance import code_identity, same_code
    from resbench.results.records import (iter_records, record_path, record_status,
                                          write_json_atomic)
    from resbench.sweeps.run import sweep_lock

    want = {}
    code = code_identity()
    for rc in cells:
        if record_status(root, rc, code)[0] == "missing":
            want.setdefault((rc.spec_hash, rc.cell.seed), rc)
    if not want or not out.is_dir():
        return []
    found: dict[tuple, tuple[Path, dict]] = {}
    for other in sorted(out.iterdir()):
        if other == root or not other.is_dir() or other.name.startswith(".") \
                or other.name.endswith("-checkpoint-evals"):
            continue
        for path, rec in iter_records(other):
            key = (rec["spec_hash"], rec["cell"]["seed"])
            if key in want and key not in found and \
                    (reuse_stale or same_code(rec["code"], code)):
                found[key] = (path, rec)
    shared = []
    if not found:
        return shared
    with sweep_lock(root):
        for key, (path, rec) in found.items():
            rc = want[key]
            dest = record_path(root, rc.cell)
            if dest.exists():                        # written since by another sweep
                continue
            rel = path.relative_to(out)
            copy = {**rec, "cell": rc.cell.to_dict(),
                    "extra": {**rec.get("extra", {}), "shared_from": {
                        "study": rel.parts[0], "record": rel.as_posix(), "cell": rec["cell"]}}}
            write_json_atomic(dest, copy)
            shared.append({"cell": rc.cell.key, "from": rel.as_posix()})
            if progress is not None:
                progress.note(f"shared: {rc.cell.key} is the same run as {rel.as_posix()} "
                              f"(same resolved spec and seed); its record is copied, not "
                              f"trained again")
    return shared


def _records_of_arm(arm: Arm, backend: str, records: list[dict]) -> list[dict]:
    """Every record of ``arm`` on ``backend`` (its method and method overrides), whatever its
    budget, by seed."""
    want = {"method": arm.method_overrides} if arm.method_overrides else {}
    return sorted((r for r in records if r["cell"]["backend"] == backend
                   and r["cell"]["method"] == arm.method and r["cell"]["task"] == arm.task
                   and r["cell"].get("overrides", {}) == want),
                  key=lambda r: r["cell"]["seed"])


def arm_records(arm: Arm, backend: str, records: list[dict],
                train_episodes: int | None = None) -> list[dict]:
    """The records of ``arm`` on ``backend`` (its method and method overrides), by seed; with
    ``train_episodes``, those of that budget only (a study run with ``--budget-steps`` beside
    the full one leaves both in its folder) and those of 0 training episodes: a method that does
    not learn (``promp``) runs with 0 whatever the study's budget. Two records of one seed raise
    ``ValueError``: a score over them would count that seed twice."""
    recs = [r for r in _records_of_arm(arm, backend, records)
            if train_episodes is None or r["cell"]["train_episodes"] in (train_episodes, 0)]
    seeds = [r["cell"]["seed"] for r in recs]
    twice = sorted({s for s in seeds if seeds.count(s) > 1})
    if twice:
        budgets = sorted({r["cell"]["train_episodes"] for r in recs if r["cell"]["seed"] in twice})
        raise ValueError(f"{arm.label} on {backend}: more than one record of seed(s) {twice} "
                         f"(training episodes {budgets}); score one budget at a time "
                         f"(--budget-steps), or move the other records out of the study's folder")
    return recs


# ----------------------------------------------------------------------------- scoring
def checkpoint_dir(study: Study, out: Path | str) -> Path:
    """Where ``score_checkpoints`` keeps its evaluation records and scores: beside the study's
    records (``out/NAME-checkpoint-evals``), so the study's tables never read them as cells."""
    return _checkpoint_dir_of(study.name, out)


def _checkpoint_dir_of(name: str, out: Path | str) -> Path:
    return Path(out) / f"{name}-checkpoint-evals"


def _scores_path(study: Study, backend: str, out: Path | str) -> Path:
    return _scores_file(study.name, backend, out)


def _scores_file(name: str, backend: str, out: Path | str) -> Path:
    """``scores-BACKEND.json`` of the study named ``name`` (beside ``checkpoint_dir``'s records)."""
    return _checkpoint_dir_of(name, out) / f"scores-{backend}.json"


def _scored_this_record(entry: dict, rec: dict) -> bool:
    """Whether a scores entry was made from this very record (not an earlier run of the same
    cell): its ``record_created`` matches; an entry of older code, without it, where its
    checkpoint iterations are the record's and its final-policy success is the record's."""
    if "record_created" in entry:
        return entry["record_created"] == rec["created"]
    its = [ck["iteration"] for ck in rec.get("extra", {}).get("checkpoints") or []]
    final = rec.get("extra", {}).get("iterations")
    return entry.get("iterations") == its and final in its and \
        entry["success"][its.index(final)] == float(rec["success_rate"])


def _shared_scores(rec: dict, backend: str, out: Path | str, cache: dict) -> dict | None:
    """The source study's checkpoint scores of a record copied by ``share_identical_cells``
    (None if it is not shared, or its source has not scored it); ``cache`` keeps each source
    study's scores file as read once (None: missing or unreadable)."""
    src = rec.get("extra", {}).get("shared_from")
    if not src:
        return None
    if src["study"] not in cache:
        try:
            cache[src["study"]] = json.loads(
                _scores_file(src["study"], backend, out).read_text())["records"]
        except (FileNotFoundError, json.JSONDecodeError, KeyError):
            cache[src["study"]] = None
    scores = cache[src["study"]]
    if scores is None:
        return None
    entry = scores.get(_record_key({"cell": src["cell"], "spec_hash": rec["spec_hash"]}))
    if entry is None or not _scored_this_record(entry, rec):
        return None
    return {**entry, "shared_from": src["record"]}


def load_checkpoint_scores(study: Study, backend: str, out: Path | str) -> dict:
    """``{record key: {"iterations", "success", "score"}}`` written by ``score_checkpoints``
    (empty if it has not run); the key is ``seed<seed>-<key_hash>-<spec_hash[:12]>``."""
    try:
        return json.loads(_scores_path(study, backend, out).read_text())["records"]
    except FileNotFoundError:
        return {}


def _record_key(rec: dict) -> str:
    return f"seed{rec['cell']['seed']}-{rec['cell']['key_hash']}-{rec['spec_hash'][:12]}"


def _queue_eval(policy_dir: str, task: str, backend: str, seed: int, name: str | None,
                dest: Path, jobs: list) -> Path:
    """The eval record path (under ``dest``) of the policy in ``policy_dir`` on ``seed``'s
    evaluation set of ``task`` on ``backend``; its ``_run_evals`` job is added to ``jobs``
    unless the record is there with the same spec (scored before, same policy and protocol).
    ``name`` labels the eval cell (None: the policy's default name)."""
    from resbench.evaluate import locate_policy, resolve_eval_cell
    from resbench.results.records import load_record, record_path

    rc = resolve_eval_cell(task, backend, seed, locate_policy(policy_dir), name, {})
    path = record_path(dest, rc.cell)
    try:
        if load_record(path)["spec_hash"] == rc.spec_hash:
            return path                                  # scored before
    except Exception:                                    # missing or unreadable: score it
        pass
    jobs.append((policy_dir, task, backend, seed, name, path))
    return path


def _eval_job(rec: dict, policy_dir: str, tag: str, backend: str, dest: Path,
              jobs: list) -> Path:
    """``_queue_eval`` of a policy saved by the study run ``rec`` (a checkpoint, or its prior),
    on the run's seed. One record per policy: a record's path is its cell (not the policy), so
    the name carries the run (method, key) and ``tag`` (the checkpoint's iteration, or
    "prior")."""
    name = f"{rec['cell']['method']}@{backend}.{rec['cell']['key_hash']}.{tag}"
    return _queue_eval(policy_dir, rec["cell"]["task"], backend, rec["cell"]["seed"], name,
                       dest, jobs)


def score_checkpoints(study: Study, backend: str, out: Path | str, workers: int = 1,
                      progress=None) -> dict:
    """Score every saved checkpoint of the study's records on ``backend`` on the protocol's
    **whole** evaluation set of its seed (50 episodes; ``benchmark eval``'s machinery), where
    training scored them on the 10-episode curve subset only. The final checkpoint is the
    final policy, which the runner already scored on the whole set: its record's
    ``success_rate`` is taken, not recomputed. Resumable (one eval record per checkpoint under
    ``checkpoint_dir``); writes ``scores-BACKEND.json`` there, which ``study_table`` then
    uses. Records whose checkpoint files are gone (another machine, a new checkout) keep the
    scores this function gave them before, where ``scores-BACKEND.json`` has them for that
    very record (``_scored_this_record``), else the curve-subset score; records shared from
    another study (``share_identical_cells``) take that study's scores of them where it has
    them (``shared_from`` in the entry). Each run's frozen prior
    alone (the BC policy saved in its ``prior/``) is scored on the same set too
    (``prior_success``; the table's "prior alone"). Returns the timing."""
    from resbench.results.records import load_record

    records, _ = load_cells(Path(out) / study.name)
    dest = checkpoint_dir(study, out)
    before = load_checkpoint_scores(study, backend, out)
    scores, jobs, missing, kept = {}, [], 0, 0
    done_before: set[str] = set()            # entries taken whole (shared, or scored before)
    sources: dict = {}                       # source studies' scores, read once
    for arm in study.arms:
        for rec in _records_of_arm(arm, backend, records):
            entry = _shared_scores(rec, backend, out, sources)
            if entry is not None:            # the same run, scored by the study it came from
                scores[_record_key(rec)] = entry
                done_before.add(_record_key(rec))
                continue
            cks = rec.get("extra", {}).get("checkpoints") or []
            if not cks:
                continue
            entry = {"iterations": [], "success": [], "eval_records": [],
                     "record_created": rec["created"]}
            for ck in cks:
                entry["iterations"].append(ck["iteration"])
                if ck["iteration"] == rec["extra"].get("iterations"):
                    entry["success"].append(float(rec["success_rate"]))    # the final policy
                    entry["eval_records"].append(None)
                    continue
                if not (Path(ck["path"]) / "policy.json").is_file():
                    entry = None
                    old = before.get(_record_key(rec))
                    if old is not None and _scored_this_record(old, rec):
                        scores[_record_key(rec)] = old   # scored before (files gone since)
                        done_before.add(_record_key(rec))
                        kept += 1
                    else:
                        missing += 1
                    break
                entry["eval_records"].append(
                    str(_eval_job(rec, ck["path"], f"it{ck['iteration']}", backend, dest, jobs)))
                entry["success"].append(None)
            if entry is None:
                continue
            # the run's frozen prior alone (its BC policy, saved beside the run) on the same set
            ckpt = rec["extra"].get("checkpoint")
            prior = Path(ckpt) / "prior" if ckpt else None
            entry["prior_eval_record"] = None if prior is None or \
                not (prior / "policy.json").is_file() else \
                str(_eval_job(rec, str(prior), "prior", backend, dest, jobs))
            scores[_record_key(rec)] = entry
    t0 = time.perf_counter()
    _run_evals(jobs, workers, progress, lambda i, job, rec: (
        f"checkpoints: {i}/{len(jobs)} scored (seed {job[3]}, "
        f"success {rec['success_rate']:.2f})"))
    for key, entry in scores.items():
        if key in done_before:
            continue
        entry["success"] = [s if s is not None else float(load_record(Path(p))["success_rate"])
                            for s, p in zip(entry["success"], entry["eval_records"])]
        entry["score"] = float(np.mean(entry["success"]))
        p = entry["prior_eval_record"]
        entry["prior_success"] = None if p is None else float(load_record(Path(p))["success_rate"])
    timing = {"evaluations": len(jobs), "wall_s": time.perf_counter() - t0,
              "records_without_checkpoint_files": missing,
              "kept_scores_without_checkpoint_files": kept}
    if not scores and not missing:
        return timing                     # no run of this study saves checkpoints (e.g. SAC)
    dest.mkdir(parents=True, exist_ok=True)
    with atomic_write(_scores_path(study, backend, out)) as f:
        json.dump({"study": study.name, "backend": backend, "records": scores,
                   "timing": timing}, f, indent=1)
    return timing


def _score(rec: dict, full: dict | None = None) -> float:
    """The study's score of one record: the mean of its last checkpoints on the whole
    evaluation set where ``score_checkpoints`` has them (``full``), else on the curve subset
    (``extra.score_last_checkpoints``), else the final policy's success."""
    if full is not None and _record_key(rec) in full:
        return float(full[_record_key(rec)]["score"])
    s = rec.get("extra", {}).get("score_last_checkpoints")
    return float(rec["success_rate"] if s is None else s)


def _mean_prior(recs: list[dict], full: dict) -> float | None:
    """The mean success of the arm's frozen priors alone on the whole evaluation set (scored by
    ``score_checkpoints``), over the seeds that have it; None if none has."""
    v = [full[k].get("prior_success") for k in map(_record_key, recs) if k in full]
    v = [x for x in v if x is not None]
    return float(np.mean(v)) if v else None


def _mean_train_curve(recs: list[dict]) -> list[dict] | None:
    """The arm's training success per tenth of the run (``extra.train_curve`` of residual
    PPO), the mean over the seeds whose records have it; None if none has."""
    curves = [r.get("extra", {}).get("train_curve") for r in recs]
    curves = [c for c in curves if c]
    if not curves or len({len(c) for c in curves}) != 1:
        return None
    out = []
    for points in zip(*curves):
        rates = [p["success_rate"] for p in points if p["success_rate"] is not None]
        out.append({"env_steps": int(np.mean([p["env_steps"] for p in points])),
                    "success_rate": float(np.mean(rates)) if rates else None,
                    "seeds": len(rates)})
    return out


def study_table(study: Study, backend: str, out: Path | str, rng_seed: int = 0,
                reps: int = 2000, confidence: float = 0.95, budget_steps: int | None = None,
                episode_steps: Callable[[str], int] = _episode_steps,
                ) -> tuple[list[dict], list[str]]:
    """One row per arm that has records on ``backend`` of one budget: ``(rows, notes)``; notes
    name the records left out (failed or unreadable, or of another budget) and arms without
    records. The budget: ``budget_steps`` env steps where given (training episodes as
    ``run_study`` makes them, with ``episode_steps``); else the study's own where it is in
    training episodes (block insertion's 50); else the largest an arm's records have (the CLI
    passes the run's budget, so its table is of the run it made)."""
    root = Path(out) / study.name
    rows, notes, scores = [], [], {}
    if not root.is_dir():
        return rows, [f"no records under {root}"]
    records, skipped = load_cells(root)
    notes += [f"left out {p}: {why}" for p, why in skipped]
    full = load_checkpoint_scores(study, backend, out)
    for arm in study.arms:
        every = _records_of_arm(arm, backend, records)
        if budget_steps is not None or study.train_episodes is not None:
            n_train = _train_episodes(study, arm.task, budget_steps, episode_steps)
        else:
            n_train = max((r["cell"]["train_episodes"] for r in every), default=None)
        recs = arm_records(arm, backend, records, n_train) if every else []
        others = [r for r in every if r["cell"]["train_episodes"] not in (n_train, 0)]
        if others:
            budgets = sorted({r["cell"]["train_episodes"] for r in others})
            notes.append(f"{arm.label}: left out {len(others)} records of another budget "
                         f"(training episodes {budgets}, this table's {n_train}; "
                         f"--budget-steps tables them)")
        if not recs:
            notes.append(f"{arm.label}: no records on {backend}" if not every else
                         f"{arm.label}: no records on {backend} of {n_train} training episodes")
            continue
        x = np.array([_score(r, full) for r in recs])[:, None]
        on_full = sum(_record_key(r) in full for r in recs)
        if any(r.get("extra", {}).get("checkpoints") for r in recs) and on_full < len(recs):
            notes.append(f"{arm.label}: {len(recs) - on_full} of {len(recs)} runs scored on "
                         f"the 10-episode curve subset (their checkpoints not yet on the whole "
                         f"evaluation set: `benchmark study {study.name} --backend {backend} "
                         f"--score-checkpoints`)")
        src = sorted({r["extra"]["shared_from"]["study"] for r in recs
                      if r.get("extra", {}).get("shared_from")})
        if src:
            n = sum(bool(r.get("extra", {}).get("shared_from")) for r in recs)
            notes.append(f"{arm.label}: {n} of {len(recs)} runs shared with study "
                         f"{' / '.join(src)} (the same resolved cell and seed, trained once)")
        scores[arm.label] = (arm.task, x)
        ss_iqm, _ = stats.derive_seed(rng_seed, study.name, arm.label, backend).spawn(2)
        lo, hi = stats.stratified_bootstrap_ci(x, stats.iqm, np.random.default_rng(ss_iqm),
                                               reps=reps, confidence=confidence)
        steps = [r["extra"].get("env_steps") for r in recs]
        walls = [r.get("wall_time_s") for r in recs]
        rows.append({"arm": arm.label, "task": arm.task, "method": arm.method,
                     "backend": backend, "seeds": [r["cell"]["seed"] for r in recs],
                     "per_seed": x[:, 0].tolist(), "iqm": stats.iqm(x), "ci_low": lo,
                     "ci_high": hi, "mean": stats.mean(x),
                     "std": float(np.std(x, ddof=1)) if len(recs) > 1 else math.nan,
                     "final_success_mean": float(np.mean([r["success_rate"] for r in recs])),
                     "env_steps": int(np.mean([s for s in steps if s is not None]))
                     if any(s is not None for s in steps) else None,
                     "train_episodes": recs[0]["cell"]["train_episodes"],
                     "wall_s_per_run": float(np.mean([w for w in walls if w is not None]))
                     if any(w is not None for w in walls) else None,
                     "score_on_full_set": on_full,
                     "prior_mean": _mean_prior(recs, full),
                     "train_curve": _mean_train_curve(recs),
                     "published": arm.published, "poi": math.nan, "poi_ci_low": math.nan,
                     "poi_ci_high": math.nan})
    if study.baseline and study.baseline in scores:
        btask, y = scores[study.baseline]
        for row in rows:
            task, x = scores[row["arm"]]
            if row["arm"] == study.baseline or task != btask:
                continue
            ss = stats.derive_seed(rng_seed, study.name, row["arm"], backend, "poi")
            row["poi"] = stats.probability_of_improvement(x, y)
            row["poi_ci_low"], row["poi_ci_high"] = stats.probability_of_improvement_ci(
                x, y, np.random.default_rng(ss), reps=reps, confidence=confidence)
    return rows, notes


def to_markdown(study: Study, rows: list[dict], notes: list[str]) -> str:
    base = f"P(> {study.baseline}) [95 % CI]" if study.baseline else "P(> baseline)"
    lines = [f"**{study.title}** — published: {study.published_finding}.", "",
             f"| arm | engine | seeds | env steps / run | score IQM [95 % CI] | mean ± std | "
             f"{base} | final policy, 50 episodes (mean) | prior alone (mean) | published |",
             "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        poi = "—" if math.isnan(r["poi"]) else \
            f"{r['poi']:.2f} [{r['poi_ci_low']:.2f}, {r['poi_ci_high']:.2f}]"
        p = r["published"]
        pub = "—" if p is None else (f"{100 * p[0]:.0f}–{100 * p[1]:.0f} %"
                                     if isinstance(p, (list, tuple)) else f"{100 * p:.1f} %")
        lines.append(f"| {r['arm']} | {r['backend']} | {len(r['seeds'])} | "
                     f"{r['env_steps'] or '—'} | {_f(r['iqm'])} [{_f(r['ci_low'])}, "
                     f"{_f(r['ci_high'])}] | {_f(r['mean'])} ± {_f(r['std'])} | {poi} | "
                     f"{_f(r['final_success_mean'])} | "
                     f"{'—' if r.get('prior_mean') is None else _f(r['prior_mean'])} | {pub} |")
    lines += [""] + [f"- {n}" for n in notes]
    return "\n".join(lines).rstrip() + "\n"


def plot_study(study: Study, rows: list[dict], path: Path | str) -> Path:
    """Points with CI bars per arm (IQM of the study's score), the published value as a
    cross where the study reports one, the prior alone (mean over seeds) as a grey dashed
    line where it was scored; beside it, where the records have one, each arm's
    training success over the run (mean over seeds, one colour per arm)."""
    from matplotlib.figure import Figure

    curves = [r for r in rows if r.get("train_curve")]
    width = max(4.0, 1.1 * len(rows) + 1.5)
    fig = Figure(figsize=(width + (4.5 if curves else 0), 3.8), layout="constrained")
    if curves:
        ax, axc = fig.subplots(1, 2, width_ratios=[width, 4.5])
        for k, r in enumerate(rows):
            if not r.get("train_curve"):
                continue
            pts = [(p["env_steps"], p["success_rate"]) for p in r["train_curve"]
                   if p["success_rate"] is not None]
            axc.plot([x / 1000 for x, _ in pts], [y for _, y in pts], marker=".",
                     color=f"C{k % 10}", label=r["arm"])
        axc.set_xlabel("env steps (thousands)")
        axc.set_ylabel("training success (stochastic policy)")
        axc.set_ylim(-0.02, 1.02)
        axc.grid(alpha=0.3)
        axc.legend(fontsize="x-small", loc="best")
        axc.set_title("training episodes, tenths of the run", fontsize="medium")
    else:
        ax = fig.subplots()
    xs = np.arange(len(rows))
    for i, r in enumerate(rows):
        colour = f"C{i % 10}"                    # the arm's colour in both panels
        ax.errorbar(i, r["iqm"], yerr=[[r["iqm"] - r["ci_low"]], [r["ci_high"] - r["iqm"]]],
                    fmt="o", color=colour, capsize=4, label="ResBench (IQM, 95 % CI)"
                    if i == 0 else None)
        ax.scatter(np.full(len(r["per_seed"]), i + 0.12), r["per_seed"], s=10, color=colour,
                   alpha=0.4, label="seeds" if i == 0 else None)
        if r.get("prior_mean") is not None:      # the frozen prior alone, as scored beside it
            ax.hlines(r["prior_mean"], i - 0.3, i + 0.3, colors="grey", linestyles="--",
                      label="prior alone (mean)" if not any(
                          q.get("prior_mean") is not None for q in rows[:i]) else None)
        p = r["published"]
        if p is not None:
            label = "published" if not any(q["published"] is not None for q in rows[:i]) \
                else None
            if isinstance(p, (list, tuple)):
                ax.plot([i - 0.15, i - 0.15], p, color="black", lw=3, alpha=0.5, label=label)
            else:
                ax.scatter(i - 0.15, p, marker="x", s=60, color="black", label=label)
    ax.set_xticks(xs, [r["arm"] for r in rows], rotation=20, ha="right", fontsize="small")
    ax.set_ylim(-0.02, 1.02)
    ax.set_ylabel("success (study score)")
    backend = rows[0]["backend"] if rows else ""
    ax.set_title(f"{study.name} — {backend}", fontsize="medium")
    ax.grid(alpha=0.3, axis="y")
    ax.legend(fontsize="x-small", loc="best")
    path = Path(path)
    with atomic_write(path, "wb") as f:
        fig.savefig(f, format="png", dpi=120)
    return path


def write_outputs(study: Study, backend: str, out: Path | str,
                  budget_steps: int | None = None) -> tuple[Path, str]:
    """Table (md, json, csv) and figure of ``study`` on ``backend`` under ``out/NAME``, of the
    records of one budget (``study_table``'s ``budget_steps``)."""
    import csv
    import io

    rows, notes = study_table(study, backend, out, budget_steps=budget_steps)
    root = Path(out) / study.name
    root.mkdir(parents=True, exist_ok=True)
    md = to_markdown(study, rows, notes)
    with atomic_write(root / f"table-{backend}.md") as f:
        f.write(md)
    with atomic_write(root / f"table-{backend}.json") as f:
        json.dump({"study": study.name, "backend": backend, "rows": rows, "notes": notes,
                   "published_finding": study.published_finding}, f, indent=1)
    buf = io.StringIO()
    if rows:
        lists = ("per_seed", "seeds", "train_curve")        # in the JSON only
        w = csv.DictWriter(buf, fieldnames=[k for k in rows[0] if k not in lists])
        w.writeheader()
        for r in rows:
            w.writerow({k: v for k, v in r.items() if k not in lists})
    with atomic_write(root / f"table-{backend}.csv", newline="") as f:
        f.write(buf.getvalue())
    if rows:
        plot_study(study, rows, root / f"{study.name}-{backend}.png")
    return root, md


# ----------------------------------------------------------------------------- consistency
def _prior_config(arm: Arm):
    from resbench.baselines.priors.bc_method import DART_PRIOR, BcMethodConfig
    return BcMethodConfig(**{**DART_PRIOR, **arm.method_overrides.get("prior", {})})


def consistency_analysis(backend: str, out: Path | str, dataset_path: Path | str | None = None,
                         progress=None) -> dict:
    """Study 5's analysis on ``backend``: the t-SNE map of the pool (the first 500 successful
    episodes of the study's 2,500-episode collection, collected first if it is not cached),
    coloured by return, with each arm's subset drawn by the ``bc`` method's own selection
    (``BcMethod._select``, so the figure shows what the priors train on), and per subset its
    mean return, similarity and centred similarity beside the published similarity. Writes
    ``out/consistency/analysis-B.json`` and ``consistency-tsne-B.png``; returns the JSON."""
    from resbench.baselines.priors.bc_method import BcMethod
    from resbench.datasets import teacher_dataset_for
    from resbench.tasks.demos.consistency import pool_map
    from resbench.tasks.demos.dataset import load_dataset
    from resbench.tasks.env import make_task

    study = STUDIES["consistency"]
    cfgs = {a.label: _prior_config(a) for a in study.arms}
    first = next(iter(cfgs.values()))
    t0 = time.perf_counter()
    if dataset_path is None:
        spec, task = make_task(study.arms[0].task)
        dataset_path = teacher_dataset_for(spec, task.config, backend, first.demos, first.noise,
                                           first.dataset_seed, progress=progress)
    ds = load_dataset(dataset_path)
    t_data = time.perf_counter() - t0
    pm = pool_map(ds, first.pool)
    t1 = time.perf_counter()
    emb = pm.embedding
    t_tsne = time.perf_counter() - t1
    subsets = {}
    for label, cfg in cfgs.items():
        ids, st = BcMethod(cfg)._select(ds, np.random.default_rng(0), pm)
        subsets[label] = {"rule": {"subset": cfg.subset, "subset_n": cfg.subset_n,
                                   "clusters": cfg.clusters, "pool": cfg.pool},
                          "episode_ids": ids, **st,
                          "published_similarity": CONSISTENCY_PUBLISHED_SIMILARITY.get(label)}
    res = {"study": study.name, "backend": backend, "dataset_id": ds.id,
           "dataset_episodes": len(ds), "pool": list(pm.ids),
           "pool_returns": pm.returns.tolist(), "embedding": emb.tolist(),
           "subsets": subsets, "dataset_s": t_data, "tsne_s": t_tsne,
           "metric": "mean pairwise cosine similarity of the executed action trajectories "
                     "resampled to 50 points (resbench.tasks.demos.consistency.similarity); "
                     "centred: after subtracting the pool's mean trajectory"}
    root = Path(out) / study.name
    root.mkdir(parents=True, exist_ok=True)
    with atomic_write(root / f"analysis-{backend}.json") as f:
        json.dump(res, f, indent=1)
    plot_consistency(res, root / f"consistency-tsne-{backend}.png")
    return res


def consistency_markdown(res: dict) -> str:
    lines = [f"**Consistency subsets** ({res['backend']}, pool of {len(res['pool'])} successful "
             f"episodes of dataset {res['dataset_id']}; t-SNE {res['tsne_s']:.0f} s)", "",
             "| subset | rule | n | mean return | similarity | centred similarity | "
             "published similarity |", "|---|---|---:|---:|---:|---:|---:|"]
    for label, s in res["subsets"].items():
        r = s["rule"]
        rule = f"{r['subset']}" + (f", k = {r['clusters']}" if r["subset"].startswith(
            "consistency") else "")
        pub = "—" if s["published_similarity"] is None else f"{s['published_similarity']:.4f}"
        lines.append(f"| {label} | {rule} | {s['n']} | {s['mean_return']:.2f} | "
                     f"{_f(s['similarity'], 4)} | {_f(s['centred_similarity'], 4)} | {pub} |")
    return "\n".join(lines) + "\n"


def plot_consistency(res: dict, path: Path | str) -> Path:
    """The pool's t-SNE map coloured by return, each subset's members outlined."""
    from matplotlib.figure import Figure

    emb = np.asarray(res["embedding"])
    ret = np.asarray(res["pool_returns"])
    where = {e: i for i, e in enumerate(res["pool"])}
    fig = Figure(figsize=(6.4, 5.0), layout="constrained")
    ax = fig.subplots()
    sc = ax.scatter(emb[:, 0], emb[:, 1], c=ret, s=12, cmap="viridis", alpha=0.85)
    fig.colorbar(sc, ax=ax, label="episode return")
    marks = {"consistency 10": ("o", "C3", 90), "reward 10": ("s", "C1", 70),
             "consistency (reward) 50": ("D", "C0", 40)}
    for label, (m, col, size) in marks.items():
        s = res["subsets"].get(label)
        if not s:
            continue
        rows = [where[i] for i in s["episode_ids"]]
        ax.scatter(emb[rows, 0], emb[rows, 1], s=size, marker=m, facecolors="none",
                   edgecolors=col, linewidths=1.2, label=f"{label} (return "
                                                         f"{s['mean_return']:.1f})")
    ax.set_title(f"t-SNE of {len(ret)} successful trajectories — {res['backend']}",
                 fontsize="medium")
    ax.set_xticks([])
    ax.set_yticks([])
    ax.legend(fontsize="x-small", loc="best")
    path = Path(path)
    with atomic_write(path, "wb") as f:
        fig.savefig(f, format="png", dpi=120)
    return path


# ----------------------------------------------------------------------------- transfer
TRANSFER_METHODS = ("residual-variance-gate", "residual-distance-gate")
"""The gates whose policies are moved across engines (``benchmark study transfer``)."""


#: Env worker processes of one checkpoint's scoring when the checkpoints are scored one at a
#: time (``_run_evals`` with ``workers <= 1``): a residual-PPO cell's two, one per core.
EVAL_ENV_WORKERS = 2


def _eval_one(checkpoint: str, task: str, backend: str, seed: int,
              name: str | None = None, env_workers: int = 0) -> dict:
    """Worker: the record of the saved policy ``checkpoint`` scored on ``backend`` (records
    named ``name``, default the policy's own ``<method>@<engine>``), its episodes over
    ``env_workers`` processes where the policy is stateless (``run_eval``)."""
    import torch

    from resbench.evaluate import locate_policy, resolve_eval_cell, run_eval
    torch.set_num_threads(1)
    ref = locate_policy(checkpoint)
    return run_eval(resolve_eval_cell(task, backend, seed, ref, name, {}), ref,
                    workers=env_workers)


def _run_evals(jobs: list[tuple], workers: int, progress, describe) -> None:
    """Score each job ``(checkpoint, task, backend, seed, name, path)`` with ``_eval_one`` — in
    this process with ``workers <= 1`` (each job's episodes over ``EVAL_ENV_WORKERS`` env
    processes, so both cores work), else in a pool of ``workers`` spawned processes —
    writing each record atomically to ``path`` as it finishes, and telling ``progress`` (a
    ``sweeps.progress.Progress``, or None) ``describe(i, job, record)``."""
    import concurrent.futures as cf
    import multiprocessing as mp

    from resbench.results.records import write_json_atomic

    def done(i: int, job: tuple, rec: dict) -> None:
        write_json_atomic(job[5], rec)
        if progress is not None:
            progress.note(describe(i, job, rec))
    if jobs and workers <= 1:
        for i, job in enumerate(jobs, 1):
            done(i, job, _eval_one(*job[:5], env_workers=EVAL_ENV_WORKERS))
    elif jobs:
        with cf.ProcessPoolExecutor(max_workers=workers,
                                    mp_context=mp.get_context("spawn")) as pool:
            futures = {pool.submit(_eval_one, *job[:5]): job for job in jobs}
            for i, fut in enumerate(cf.as_completed(futures), 1):
                done(i, futures[fut], fut.result())


def run_transfer(out: Path | str, workers: int = 2, seeds: Sequence[int] | None = None,
                 progress=None, train_backends: Sequence[str] | None = None,
                 reuse_stale: bool = False) -> dict:
    """``benchmark study transfer``: train the two gates on each engine (the block-insertion
    study's cells, shared with it under ``out/block-insertion``), then score every trained
    policy on the **other** engine with ``benchmark eval``'s machinery into
    ``out/transfer/``. ``train_backends`` limits the training engines (one direction of the
    transfer); ``reuse_stale`` keeps trained records made by other code (the sweep's rule).
    Resumable on both steps; returns the timing."""
    from resbench.sweeps.executors import LocalExecutor

    base = STUDIES["block-insertion"]
    gates = Study(base.name, base.title, tuple(base.arm(m) for m in TRANSFER_METHODS),
                  base.published_finding, seeds=base.seeds, train_episodes=base.train_episodes)
    seeds = tuple(base.seeds if seeds is None else seeds)
    timing = {"train": {}, "eval_wall_s": None}
    trains = tuple(gates.backends if train_backends is None else train_backends)
    for backend in trains:
        timing["train"][backend] = run_study(gates, backend, out, LocalExecutor(workers),
                                             seeds=seeds, progress=progress,
                                             reuse_stale=reuse_stale,
                                             write_timing=False)["wall_s"]
    records, _ = load_cells(Path(out) / base.name)
    dest = Path(out) / "transfer"
    jobs = []
    for arm in gates.arms:
        for backend in trains:
            other = next(b for b in gates.backends if b != backend)
            n_train = _train_episodes(gates, arm.task, None, _episode_steps)
            for rec in arm_records(arm, backend, records, n_train):
                if rec["cell"]["seed"] not in seeds:
                    continue
                ckpt = rec["extra"].get("checkpoint")
                if not ckpt:
                    raise ValueError(f"{rec['cell']['key_hash']}: the record names no saved "
                                     f"policy (extra.checkpoint); rerun it with checkpoints")
                _queue_eval(ckpt, rec["cell"]["task"], other, rec["cell"]["seed"], None, dest,
                            jobs)
    t0 = time.perf_counter()
    _run_evals(jobs, workers, progress, lambda i, job, rec: (
        f"transfer: {i}/{len(jobs)} scored on {job[2]} (seed {job[3]}, "
        f"success {rec['success_rate']:.2f})"))
    timing["eval_wall_s"] = time.perf_counter() - t0
    timing["evaluations"] = len(jobs)
    dest.mkdir(parents=True, exist_ok=True)
    # one timing file per set of training engines, so one direction never overwrites the other's
    with atomic_write(dest / f"timing-{'-'.join(trains)}.json") as f:
        json.dump(timing, f, indent=1)
    return timing


def transfer_table(out: Path | str, rng_seed: int = 0, reps: int = 2000) -> tuple[list[dict], str]:
    """Per method, train engine × eval engine: IQM [95 % CI] of the success rate over seeds
    (same-engine cells: the study's own records; cross-engine: ``out/transfer``)."""
    base = STUDIES["block-insertion"]
    own, _ = load_cells(Path(out) / base.name)
    cross_dir = Path(out) / "transfer"
    cross, _ = load_cells(cross_dir) if cross_dir.is_dir() else ([], [])
    rows = []
    for method in TRANSFER_METHODS:
        for train in base.backends:
            for ev in base.backends:
                if train == ev:
                    arm = base.arm(method)
                    recs = arm_records(arm, train, own,
                                       _train_episodes(base, arm.task, None, _episode_steps))
                else:
                    recs = [r for r in cross if r["cell"]["method"] == f"{method}@{train}"
                            and r["cell"]["backend"] == ev]
                if not recs:
                    continue
                x = np.array([r["success_rate"] for r in recs])[:, None]
                ss = stats.derive_seed(rng_seed, "transfer", method, train, ev)
                lo, hi = stats.stratified_bootstrap_ci(x, stats.iqm, np.random.default_rng(ss),
                                                       reps=reps)
                rows.append({"method": method, "train": train, "eval": ev,
                             "seeds": sorted(r["cell"]["seed"] for r in recs),
                             "iqm": stats.iqm(x), "ci_low": lo, "ci_high": hi,
                             "mean": stats.mean(x)})
    lines = []
    for method in TRANSFER_METHODS:
        mine = {(r["train"], r["eval"]): r for r in rows if r["method"] == method}
        if not mine:
            continue
        lines += [f"**{method}** (rows: trained on; columns: evaluated on; IQM [95 % CI] over "
                  f"seeds, 50 held-out episodes each)", "",
                  "| trained on | " + " | ".join(f"eval {b}" for b in base.backends) + " |",
                  "|---|" + "---:|" * len(base.backends)]
        for train in base.backends:
            cells = []
            for ev in base.backends:
                r = mine.get((train, ev))
                cells.append("—" if r is None else
                             f"{r['iqm']:.2f} [{r['ci_low']:.2f}, {r['ci_high']:.2f}] "
                             f"({len(r['seeds'])} seeds)")
            lines.append(f"| {train} | " + " | ".join(cells) + " |")
        lines.append("")
    return rows, "\n".join(lines)
