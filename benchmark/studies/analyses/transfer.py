"""The transfer study (``benchmark study transfer``): the block-insertion gates trained on each
engine (the block-insertion study's own cells, shared with it under ``OUT/block-insertion``) and
scored on the other with ``benchmark eval``'s machinery, a 2×2 table (train engine × eval engine)
per method. Registered as the transfer study's run and table hooks (``run_hook``,
``table_hook``).
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Sequence

import numpy as np

from resbench.core.atomic import atomic_write
from resbench.results import stats
from resbench.results.tables import load_cells
from resbench.studies.catalogue import Study
from resbench.studies.records import arm_records
from resbench.studies.run import episodes_per_run, run_study, task_episode_steps
from resbench.studies.scoring import queue_eval, run_evals
from resbench.studies.steps import MissingRecords, StudyRequest
from resbench.sweeps.executors import LocalExecutor


def run_hook(study: Study, request: StudyRequest) -> None:
    """``run_transfer`` on the engines asked for (``request.backend``; None: both). The gates
    train at their study's budget on a local pool of ``request.workers``: ``budget_steps``,
    ``score_only`` and ``executor`` do not apply."""
    timing = run_transfer(
        study, request.out, workers=request.workers, seeds=request.seeds,
        progress=request.progress(),
        train_backends=None if request.backend is None else (request.backend,),
        reuse_stale=request.reuse_stale)
    request.say(f"{study.name}: training {json.dumps(timing['train'])} s, "
                f"{timing['evaluations']} cross-engine evaluations in "
                f"{timing['eval_wall_s']:.0f} s")


def table_hook(study: Study, request: StudyRequest) -> tuple[str, None]:
    """``transfer_table`` written to ``OUT/NAME/table.{md,json}``; its markdown."""
    try:
        rows, md = transfer_table(study, request.out)
    except FileNotFoundError as e:
        raise MissingRecords(f"{e}; run `benchmark study {study.name} --backend B --out "
                             f"{request.out}` (or the {study.cells_of} study) first") from None
    dest = Path(request.out) / study.name
    dest.mkdir(parents=True, exist_ok=True)
    with atomic_write(dest / "table.md") as f:
        f.write(md)
    with atomic_write(dest / "table.json") as f:
        json.dump(rows, f, indent=1)
    return md, None


def _trained(study: Study) -> Study:
    """The study's arms as a study of the one whose cells they are (``cells_of``), so its runs
    go to, and are shared with, that study's records."""
    return Study(study.cells_of, study.title, study.arms, study.finding, seeds=study.seeds,
                 train_episodes=study.train_episodes, backends=study.backends)


def run_transfer(study: Study, out: Path | str, workers: int = 2,
                 seeds: Sequence[int] | None = None, progress=None,
                 train_backends: Sequence[str] | None = None, reuse_stale: bool = False) -> dict:
    """Train the study's arms (the two gates) on each engine (``cells_of``'s cells, shared with
    it under ``out/<cells_of>``), then score every trained policy on the **other** engine with
    ``benchmark eval``'s machinery into ``out/NAME/``. ``train_backends`` limits the training
    engines (one direction of the transfer); ``reuse_stale`` keeps trained records made by
    other code (the sweep's rule). Resumable on both steps; returns the timing."""
    gates = _trained(study)
    seeds = tuple(study.seeds if seeds is None else seeds)
    timing = {"train": {}, "eval_wall_s": None}
    trains = tuple(gates.backends if train_backends is None else train_backends)
    for backend in trains:
        timing["train"][backend] = run_study(gates, backend, out, LocalExecutor(workers),
                                             seeds=seeds, progress=progress,
                                             reuse_stale=reuse_stale,
                                             write_timing=False)["wall_s"]
    records, _ = load_cells(Path(out) / gates.name)
    dest = Path(out) / study.name
    jobs = []
    for arm in gates.arms:
        for backend in trains:
            other = next(b for b in gates.backends if b != backend)
            n_train = episodes_per_run(gates, arm.task, None, task_episode_steps)
            for rec in arm_records(arm, backend, records, n_train):
                if rec["cell"]["seed"] not in seeds:
                    continue
                ckpt = rec["extra"].get("checkpoint")
                if not ckpt:
                    raise ValueError(f"{rec['cell']['key_hash']}: the record names no saved "
                                     f"policy (extra.checkpoint); rerun it with checkpoints")
                queue_eval(ckpt, rec["cell"]["task"], other, rec["cell"]["seed"], None, dest,
                           jobs)
    t0 = time.perf_counter()
    run_evals(jobs, workers, progress, lambda i, job, rec: (
        f"{study.name}: {i}/{len(jobs)} scored on {job[2]} (seed {job[3]}, "
        f"success {rec['success_rate']:.2f})"))
    timing["eval_wall_s"] = time.perf_counter() - t0
    timing["evaluations"] = len(jobs)
    dest.mkdir(parents=True, exist_ok=True)
    # one timing file per set of training engines, so one direction never overwrites the other's
    with atomic_write(dest / f"timing-{'-'.join(trains)}.json") as f:
        json.dump(timing, f, indent=1)
    return timing


def transfer_table(study: Study, out: Path | str, rng_seed: int = 0,
                   reps: int = 2000) -> tuple[list[dict], str]:
    """Per method, train engine × eval engine: IQM [95 % CI] of the success rate over seeds
    (same-engine cells: the records of ``cells_of``; cross-engine: ``out/NAME``)."""
    own, _ = load_cells(Path(out) / study.cells_of)
    cross_dir = Path(out) / study.name
    cross, _ = load_cells(cross_dir) if cross_dir.is_dir() else ([], [])
    methods = [a.method for a in study.arms]
    rows = []
    for arm in study.arms:
        for train in study.backends:
            for ev in study.backends:
                if train == ev:
                    recs = arm_records(arm, train, own,
                                       episodes_per_run(study, arm.task, None,
                                                        task_episode_steps))
                else:
                    recs = [r for r in cross if r["cell"]["method"] == f"{arm.method}@{train}"
                            and r["cell"]["backend"] == ev]
                if not recs:
                    continue
                x = np.array([r["success_rate"] for r in recs])[:, None]
                ss = stats.derive_seed(rng_seed, study.name, arm.method, train, ev)
                lo, hi = stats.stratified_bootstrap_ci(x, stats.iqm, np.random.default_rng(ss),
                                                       reps=reps)
                rows.append({"method": arm.method, "train": train, "eval": ev,
                             "seeds": sorted(r["cell"]["seed"] for r in recs),
                             "iqm": stats.iqm(x), "ci_low": lo, "ci_high": hi,
                             "mean": stats.mean(x)})
    lines = []
    for method in methods:
        mine = {(r["train"], r["eval"]): r for r in rows if r["method"] == method}
        if not mine:
            continue
        lines += [f"**{method}** (rows: trained on; columns: evaluated on; IQM [95 % CI] over "
                  f"seeds, 50 held-out episodes each)", "",
                  "| trained on | " + " | ".join(f"eval {b}" for b in study.backends) + " |",
                  "|---|" + "---:|" * len(study.backends)]
        for train in study.backends:
            cells = []
            for ev in study.backends:
                r = mine.get((train, ev))
                cells.append("—" if r is None else
                             f"{r['iqm']:.2f} [{r['ci_low']:.2f}, {r['ci_high']:.2f}] "
                             f"({len(r['seeds'])} seeds)")
            lines.append(f"| {train} | " + " | ".join(cells) + " |")
        lines.append("")
    return rows, "\n".join(lines)
