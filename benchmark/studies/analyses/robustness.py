"""The robustness study (``benchmark study robustness --backend B``): every arm's trained
policies, each scored without retraining on the protocol's held-out episodes of its seed under
every perturbation of ``resbench.studies.perturbations`` (and ``nominal``). Registered as the
study's run and table hooks (``run_hook``, ``table_hook``).

**The policies.** An arm's runs are its source study's cells: the listed study with an arm of
the same task, method and method overrides (``source_study``: block insertion's five methods
are the block-insertion study's, write-on-paper's residual-ppo and uncertainty-loss-ppo the
uncertainty study's), trained there where missing at that study's budget and seeds (``run``:
identical cells of other studies shared, not trained again); an arm no study has (write-on-
paper's bc-dart) runs as a cell of its own under ``OUT/robustness-cells``. ``--seeds`` limits
the seeds.

**The evaluations.** A run that saved its policy (``extra.checkpoint``: SAC, PPO, BC) is scored
with ``benchmark eval``'s machinery and the perturbation as task overrides (the policy, and a
ProMP prior refitted from its *training* task's demonstrations, as trained). ``promp`` saves
no policy: its cell runs again with the task overrides; its ProMP is the same, since block
insertion's demonstrations read none of the perturbed fields (tested). Each evaluation is one
record under ``OUT/robustness/evals/`` (written atomically as it finishes), skipped when its
record is there with the same resolved spec — the task config with the perturbation, the
policy's weights (SHA-256), protocol and engine — so an interrupted run resumes. As for the
transfer study, an evaluation record is judged by its spec, not by its code identity (it has
no fingerprint); the table says how many were made by other code than today's.

**The table** (``robustness_rows``): per arm × perturbation, the success over seeds as IQM
with a stratified-bootstrap 95 % CI, and the paired drop from nominal (perturbed − nominal,
seed by seed: the same policy on the same episodes) with its bootstrap CI
(``resbench.results.power.paired_mean_ci``); for block insertion also the median final
position and lateral error (``analyses.precision``). Nominal is scored again beside the
perturbations, and compared episode by episode with the source record (the table's check
that the saved policy is the one the study scored). Written to ``OUT/robustness/table-B.
{md,json}``, the figure (one panel per task × engine with records) to
``OUT/robustness/robustness.png``.
"""

from __future__ import annotations

import concurrent.futures as cf
import json
import multiprocessing as mp
import time
from pathlib import Path

from resbench.args import UsageError
from resbench.core.atomic import atomic_write
from resbench.results.records import load_record, record_path, write_json_atomic
from resbench.results.tables import load_cells
from resbench.studies.catalogue import Arm, Study, listed
from resbench.studies.perturbations import (PERTURBATION_SET_VERSION, Perturbation,
                                            perturbations_of)
from resbench.studies.records import arm_records
from resbench.studies.run import episodes_per_run, run_study, task_episode_steps
from resbench.studies.scoring import queue_eval, run_evals
from resbench.studies.steps import StudyRequest

ENGINES = {"write-on-paper-v1": ("sapien",)}
"""Engines an arm's task is scored on where not every engine of the study (the hand task is
measured on SAPIEN; ``--backend pybullet`` leaves its arms out and says so)."""
EVALS = "evals"
"""Folder of the evaluation records under ``OUT/robustness``."""
OWN_CELLS = "robustness-cells"
"""Study folder of the runs of arms that no listed study has."""


# ----------------------------------------------------------------------------- the policies
def source_study(arm: Arm, study_name: str = "robustness") -> Study | None:
    """The listed study (not ``study_name``) with an arm of ``arm``'s task, method and method
    overrides: the study whose cells are ``arm``'s runs; None if none has it."""
    for s in listed():
        if s.name == study_name:
            continue
        if any((a.task, a.method, a.method_overrides) == (arm.task, arm.method,
                                                          arm.method_overrides)
               for a in s.arms):
            return s
    return None


def _sources(study: Study, backend: str) -> list[tuple[Study, list[Arm]]]:
    """``[(source, arms)]``: the arms of ``study`` scored on ``backend``, grouped by the study
    whose cells they are (a study of the source's name, budget and seeds with just those arms;
    arms of no study: ``OWN_CELLS``, at ``study``'s budget and seeds)."""
    groups: dict[str, tuple[Study, list[Arm]]] = {}
    for arm in study.arms:
        if backend not in ENGINES.get(arm.task, study.backends):
            continue
        src = source_study(arm, study.name)
        base = src if src is not None else Study(
            OWN_CELLS, study.title, (), study.finding, seeds=study.seeds,
            budget_steps=study.budget_steps, train_episodes=study.train_episodes,
            backends=study.backends)
        groups.setdefault(base.name, (base, []))[1].append(arm)
    return [(Study(src.name, src.title, tuple(arms), src.finding, seeds=src.seeds,
                   budget_steps=src.budget_steps, train_episodes=src.train_episodes,
                   backends=src.backends), arms)
            for src, arms in groups.values()]


def _runs(source: Study, arm: Arm, backend: str, out: Path, seeds) -> list[dict]:
    """The records of ``arm``'s runs on ``backend`` (of the source study's budget), by seed."""
    records, _ = load_cells(out / source.name) if (out / source.name).is_dir() else ([], [])
    n = episodes_per_run(source, arm.task, None, task_episode_steps)
    return [r for r in arm_records(arm, backend, records, n) if r["cell"]["seed"] in seeds]


# ----------------------------------------------------------------------------- the evaluations
def _protocol(eval_episodes: int | None) -> dict:
    """The protocol overrides of scoring on the first ``eval_episodes`` held-out episodes
    (None: none); the curve subset, unused by an evaluation, shrinks with it where it must."""
    if eval_episodes is None:
        return {}
    from resbench.protocol import Protocol
    p = {"eval_episodes": eval_episodes}
    if eval_episodes < Protocol().curve_episodes:
        p["curve_episodes"] = eval_episodes
    return {"protocol": p}


def _fixed_cell(rec: dict, p: Perturbation, eval_episodes: int | None):
    """The resolved cell of the fixed method of ``rec`` (no saved policy) run again with the
    perturbation's task overrides."""
    from resbench.cell import Cell, resolve_cell
    cell = rec["cell"]
    overrides = {**({"task": p.task} if p.task else {}),
                 **({"method": cell["overrides"]["method"]}
                    if cell["overrides"].get("method") else {}),
                 **_protocol(eval_episodes)}
    return resolve_cell(Cell(task=cell["task"], method=cell["method"], backend=cell["backend"],
                             seed=cell["seed"], train_episodes=0, overrides=overrides))


def _score_fixed(rc_dict: dict) -> dict:
    """Worker: the record of a fixed method's resolved cell (``resbench.runner.run_cell``)."""
    import torch
    torch.set_num_threads(1)
    from resbench.cell import ResolvedCell
    from resbench.runner import run_cell
    return run_cell(ResolvedCell.from_dict(rc_dict))


def eval_name(rec: dict) -> str:
    """Method name of the evaluation records of a run's saved policy: ``<method>@<engine>.
    <the run's key_hash>`` (one name per run, so two arms of one method never share a
    record path)."""
    return f"{rec['cell']['method']}@{rec['cell']['backend']}.{rec['cell']['key_hash']}"


def queue(rec: dict, perturbations, dest: Path, eval_episodes: int | None,
          policy_jobs: list, fixed_jobs: list) -> None:
    """Add the evaluations of run ``rec`` under ``perturbations`` that have no record with
    today's spec under ``dest``: a saved policy's to ``policy_jobs`` (``scoring.run_evals``
    jobs), a fixed method's cells to ``fixed_jobs`` (``(resolved cell, path)``)."""
    from resbench.cell import spec_identity
    ckpt = rec.get("extra", {}).get("checkpoint")
    for p in perturbations:
        if ckpt:
            if not (Path(ckpt) / "policy.json").is_file():
                raise FileNotFoundError(
                    f"{rec['cell']['method']} seed {rec['cell']['seed']} on "
                    f"{rec['cell']['backend']}: its saved policy {ckpt} is not on this machine; "
                    f"train it again (move its record out of the study's folder) or run where "
                    f"it is")
            queue_eval(ckpt, rec["cell"]["task"], rec["cell"]["backend"], rec["cell"]["seed"],
                       eval_name(rec), dest, policy_jobs,
                       overrides={**({"task": p.task} if p.task else {}),
                                  **_protocol(eval_episodes)})
            continue
        if rec["spec"]["method"]["learns"] or rec["cell"]["method"] != "promp":
            raise ValueError(f"{rec['cell']['method']} seed {rec['cell']['seed']}: its record "
                             f"names no saved policy (extra.checkpoint), and only promp is "
                             f"rebuilt unchanged under a perturbation; rerun it with checkpoints")
        rc = _fixed_cell(rec, p, eval_episodes)
        path = record_path(dest, rc.cell)
        try:
            if spec_identity(load_record(path)["spec"]) == rc.spec_id:
                continue                                  # scored before
        except Exception:                                 # missing or unreadable: score it
            pass
        fixed_jobs.append((rc, path))


def _run_fixed(jobs: list, workers: int, progress) -> None:
    """Run the fixed methods' cells, each record written atomically as it finishes."""
    def done(i: int, path: Path, rec: dict) -> None:
        write_json_atomic(path, rec)
        if progress is not None:
            progress.note(f"robustness: {i}/{len(jobs)} fixed-method evaluations "
                          f"({rec['cell']['method']} seed {rec['cell']['seed']}, success "
                          f"{rec['success_rate']:.2f})")
    if workers <= 1:
        for i, (rc, path) in enumerate(jobs, 1):
            done(i, path, _score_fixed(rc.to_dict()))
        return
    with cf.ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn")) as pool:
        futures = {pool.submit(_score_fixed, rc.to_dict()): path for rc, path in jobs}
        for i, fut in enumerate(cf.as_completed(futures), 1):
            done(i, futures[fut], fut.result())


def run_robustness(study: Study, request: StudyRequest) -> dict:
    """Train the arms' runs where missing (their source studies' cells), then score each run
    under every perturbation of its task into ``OUT/NAME/evals``; resumable. Returns the
    timing (also written to ``OUT/NAME/timing-B.json``)."""
    out, backend = Path(request.out), request.backend
    progress = request.progress()
    timing = {"backend": backend, "perturbation_set": PERTURBATION_SET_VERSION,
              "eval_episodes": request.eval_episodes, "train": {}}
    skipped = sorted({a.task for a in study.arms
                      if backend not in ENGINES.get(a.task, study.backends)})
    for task in skipped:
        request.say(f"{study.name}: {task} is scored on {', '.join(ENGINES[task])} only; its "
                    f"arms are left out on {backend}")
    policy_jobs, fixed_jobs = [], []
    dest = out / study.name / EVALS
    for source, arms in _sources(study, backend):
        seeds = tuple(source.seeds if request.seeds is None else request.seeds)
        if not request.score_only:
            t = run_study(source, backend, out, request.make_executor(), seeds=seeds,
                          progress=progress, reuse_stale=request.reuse_stale,
                          write_timing=False)
            timing["train"][source.name] = t["wall_s"]
        for arm in arms:
            for rec in _runs(source, arm, backend, out, seeds):
                queue(rec, perturbations_of(arm.task), dest, request.eval_episodes,
                      policy_jobs, fixed_jobs)
    t0 = time.perf_counter()
    run_evals(policy_jobs, request.workers, progress, lambda i, job, rec: (
        f"robustness: {i}/{len(policy_jobs)} policy evaluations ({job[4]} seed {job[3]}, "
        f"success {rec['success_rate']:.2f})"))
    _run_fixed(fixed_jobs, request.workers, progress)
    timing.update(evaluations=len(policy_jobs) + len(fixed_jobs),
                  eval_wall_s=time.perf_counter() - t0, workers=request.workers)
    (out / study.name).mkdir(parents=True, exist_ok=True)
    with atomic_write(out / study.name / f"timing-{backend}.json") as f:
        json.dump(timing, f, indent=1)
    return timing


def table_hook(study: Study, request: StudyRequest) -> tuple[str, str]:
    """``robustness_table.write_tables``: the table of ``request.backend`` (every engine with
    records where none is given) and the figure; its markdown."""
    from resbench.studies.analyses.robustness_table import write_tables
    return write_tables(study, request)


def run_hook(study: Study, request: StudyRequest) -> None:
    """``run_robustness`` on ``request.backend``; ``score_only`` trains nothing (scores the
    runs there), ``budget_steps`` does not apply (each source study's budget)."""
    if request.budget_steps is not None:
        raise UsageError("--budget-steps does not apply to the robustness study: its policies "
                         "are their source studies' runs, at those budgets")
    t = run_robustness(study, request)
    request.say(f"{study.name} on {request.backend}: training {json.dumps(t['train'])} s, "
                f"{t['evaluations']} evaluations in {t['eval_wall_s']:.0f} s")
