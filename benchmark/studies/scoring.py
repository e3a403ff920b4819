"""Scoring a study's saved checkpoints on the protocol's whole evaluation set.

**Score.** A residual-PPO run's score is the study's: the success rate averaged over the **last
three checkpoints**, each on the protocol's whole 50-episode evaluation set of its seed
(``score_checkpoints``, run after the sweeps and by ``--score-checkpoints``; training itself
scores them on the 10-episode curve subset, ``Trained.extra["score_last_checkpoints"]``, which
the table falls back to, and says so, where the checkpoints are not scored yet). A saved policy
is scored with ``benchmark eval``'s machinery (``queue_eval``, ``run_evals``), which the
transfer study uses too.
"""

from __future__ import annotations

import concurrent.futures as cf
import json
import multiprocessing as mp
import time
from pathlib import Path

import numpy as np

from resbench.cell import spec_identity
from resbench.core.atomic import atomic_write
from resbench.evaluate import locate_policy, resolve_eval_cell, run_eval
from resbench.results.records import load_record, record_path, write_json_atomic
from resbench.results.tables import load_cells
from resbench.studies.catalogue import Study
from resbench.studies.records import checkpoint_dir_of, record_key, records_of_arm, scores_file


def checkpoint_dir(study: Study, out: Path | str) -> Path:
    """Where ``score_checkpoints`` keeps its evaluation records and scores: beside the study's
    records (``out/NAME-checkpoint-evals``), so the study's tables never read them as cells."""
    return checkpoint_dir_of(study.name, out)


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
    """The source study's checkpoint scores of a record copied by ``run.share_identical_cells``
    (None if it is not shared, or its source has not scored it); ``cache`` keeps each source
    study's scores file as read once (None: missing or unreadable)."""
    src = rec.get("extra", {}).get("shared_from")
    if not src:
        return None
    if src["study"] not in cache:
        try:
            cache[src["study"]] = json.loads(
                scores_file(src["study"], backend, out).read_text())["records"]
        except (FileNotFoundError, json.JSONDecodeError, KeyError):
            cache[src["study"]] = None
    scores = cache[src["study"]]
    if scores is None:
        return None
    entry = scores.get(record_key({"cell": src["cell"], "spec_hash": rec["spec_hash"]}))
    if entry is None or not _scored_this_record(entry, rec):
        return None
    return {**entry, "shared_from": src["record"]}


def load_checkpoint_scores(study: Study, backend: str, out: Path | str) -> dict:
    """``{record key: {"iterations", "success", "score"}}`` written by ``score_checkpoints``
    (empty if it has not run); the key is ``seed<seed>-<key_hash>-<spec_hash[:12]>``."""
    try:
        return json.loads(scores_file(study.name, backend, out).read_text())["records"]
    except FileNotFoundError:
        return {}


def queue_eval(policy_dir: str, task: str, backend: str, seed: int, name: str | None,
               dest: Path, jobs: list, overrides: dict | None = None) -> Path:
    """The eval record path (under ``dest``) of the policy in ``policy_dir`` on ``seed``'s
    evaluation set of ``task`` on ``backend``; its ``run_evals`` job is added to ``jobs``
    unless the record is there with the same spec (scored before, same policy, task config
    and protocol). ``name`` labels the eval cell (None: the policy's default name);
    ``overrides`` (``{"task": ..., "protocol": ...}``, as ``benchmark eval --set``) change the
    evaluation task or protocol (the robustness study's perturbations)."""
    overrides = overrides or {}
    rc = resolve_eval_cell(task, backend, seed, locate_policy(policy_dir), name, overrides)
    path = record_path(dest, rc.cell)
    try:
        if spec_identity(load_record(path)["spec"]) == rc.spec_id:
            return path                                  # scored before
    except Exception:                                    # missing or unreadable: score it
        pass
    jobs.append((policy_dir, task, backend, seed, name, path, overrides))
    return path


def _eval_job(rec: dict, policy_dir: str, tag: str, backend: str, dest: Path,
              jobs: list) -> Path:
    """``queue_eval`` of a policy saved by the study run ``rec`` (a checkpoint, or its prior),
    on the run's seed. One record per policy: a record's path is its cell (not the policy), so
    the name carries the run (method, key) and ``tag`` (the checkpoint's iteration, or
    "prior")."""
    name = f"{rec['cell']['method']}@{backend}.{rec['cell']['key_hash']}.{tag}"
    return queue_eval(policy_dir, rec["cell"]["task"], backend, rec["cell"]["seed"], name,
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
    another study (``run.share_identical_cells``) take that study's scores of them where it
    has them (``shared_from`` in the entry). Each run's frozen prior alone (the BC policy saved
    in its ``prior/``) is scored on the same set too (``prior_success``; the table's "prior
    alone"). Returns the timing."""
    records, _ = load_cells(Path(out) / study.name)
    dest = checkpoint_dir(study, out)
    before = load_checkpoint_scores(study, backend, out)
    scores, jobs, missing, kept = {}, [], 0, 0
    done_before: set[str] = set()            # entries taken whole (shared, or scored before)
    sources: dict = {}                       # source studies' scores, read once
    for arm in study.arms:
        for rec in records_of_arm(arm, backend, records):
            entry = _shared_scores(rec, backend, out, sources)
            if entry is not None:            # the same run, scored by the study it came from
                scores[record_key(rec)] = entry
                done_before.add(record_key(rec))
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
                    old = before.get(record_key(rec))
                    if old is not None and _scored_this_record(old, rec):
                        scores[record_key(rec)] = old   # scored before (files gone since)
                        done_before.add(record_key(rec))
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
            scores[record_key(rec)] = entry
    t0 = time.perf_counter()
    run_evals(jobs, workers, progress, lambda i, job, rec: (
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
    with atomic_write(scores_file(study.name, backend, out)) as f:
        json.dump({"study": study.name, "backend": backend, "records": scores,
                   "timing": timing}, f, indent=1)
    return timing


#: Env worker processes of one checkpoint's scoring when the checkpoints are scored one at a
#: time (``run_evals`` with ``workers <= 1``): a residual-PPO cell's two, one per core.
EVAL_ENV_WORKERS = 2


def eval_one(checkpoint: str, task: str, backend: str, seed: int,
             name: str | None = None, env_workers: int = 0,
             overrides: dict | None = None) -> dict:
    """Worker: the record of the saved policy ``checkpoint`` scored on ``backend`` (records
    named ``name``, default the policy's own ``<method>@<engine>``; ``overrides`` of the task
    and protocol as ``queue_eval``'s), its episodes over ``env_workers`` processes where the
    policy is stateless (``run_eval``)."""
    import torch
    torch.set_num_threads(1)
    ref = locate_policy(checkpoint)
    return run_eval(resolve_eval_cell(task, backend, seed, ref, name, overrides or {}), ref,
                    workers=env_workers)


def run_evals(jobs: list[tuple], workers: int, progress, describe) -> None:
    """Score each job ``(checkpoint, task, backend, seed, name, path[, overrides])`` with
    ``eval_one`` — in
    this process with ``workers <= 1`` (each job's episodes over ``EVAL_ENV_WORKERS`` env
    processes, so both cores work), else in a pool of ``workers`` spawned processes —
    writing each record atomically to ``path`` as it finishes, and telling ``progress`` (a
    ``sweeps.progress.Progress``, or None) ``describe(i, job, record)``."""
    def done(i: int, job: tuple, rec: dict) -> None:
        write_json_atomic(job[5], rec)
        if progress is not None:
            progress.note(describe(i, job, rec))
    def kw(job: tuple) -> dict:
        """The job's overrides as ``eval_one``'s keyword (none where it has none)."""
        return {"overrides": job[6]} if len(job) > 6 and job[6] else {}
    if jobs and workers <= 1:
        for i, job in enumerate(jobs, 1):
            done(i, job, eval_one(*job[:5], env_workers=EVAL_ENV_WORKERS, **kw(job)))
    elif jobs:
        with cf.ProcessPoolExecutor(max_workers=workers,
                                    mp_context=mp.get_context("spawn")) as pool:
            futures = {pool.submit(eval_one, *job[:5], **kw(job)): job for job in jobs}
            for i, fut in enumerate(cf.as_completed(futures), 1):
                done(i, futures[fut], fut.result())
