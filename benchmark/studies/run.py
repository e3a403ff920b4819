"""Running a study: its arms' cells as sweeps in one resumable pool, and cells another study
under the same ``OUT`` has already run shared, not trained again.

**Cells shared between studies.** Some arms of different studies are the same run: quality's
"random 50" is size's, and fit's "150 epochs" (BC's default) is quality's "highest 50" — other
requests, one resolved spec. A cell that has no record in its study yet, and whose resolved spec
(``spec_identity``) and seed match a current ok record of another study under the same ``OUT``, is
not trained again: that record is copied into the study with this study's request as its
``cell`` and ``extra.shared_from`` naming the source (``share_identical_cells``), and
``scoring.score_checkpoints`` takes its checkpoint scores from the source study's scores where
they are there (so the checkpoints need not be on this machine any more). Records of other code
are shared only with ``--reuse-stale``, the sweep's rule.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path
from typing import Callable, Sequence

from resbench.core.atomic import atomic_write
from resbench.cell import spec_identity
from resbench.provenance import code_identity
from resbench.results.records import (is_current_code, iter_records, record_path, record_status,
                                      write_json_atomic)
from resbench.studies.catalogue import Arm, Study
from resbench.studies.records import CHECKPOINT_EVALS
from resbench.sweeps import run as sweep_run
from resbench.sweeps.plan import resolve_all, sweep_resolver
from resbench.sweeps.spec import SweepSpec
from resbench.tasks.env import make_task_config
from resbench.tasks.registry import resolve


def task_episode_steps(task: str) -> int:
    """Env steps of one episode of ``task`` at its registered config (the config's
    ``episode_steps``; no task is built)."""
    return make_task_config(task)[1].episode_steps


def run_budget_steps(study: Study, budget_steps: int | None) -> int | None:
    """Env steps per run asked for (``budget_steps``, else the study's); None when the study's
    budget is in training episodes and no steps were asked for."""
    if budget_steps is not None:
        return int(budget_steps)
    return None if study.train_episodes is not None else study.budget_steps


def episodes_per_run(study: Study, task: str, budget_steps: int | None,
                     episode_steps: Callable[[str], int]) -> int:
    """Training episodes of one run of ``study`` on ``task``: ⌈budget / episode length⌉ of the
    budget asked for (``run_budget_steps``), else the study's own in training episodes."""
    budget = run_budget_steps(study, budget_steps)
    if budget is None:
        return study.train_episodes
    return math.ceil(budget / episode_steps(task))


def study_sweeps(study: Study, backend: str, seeds: Sequence[int],
                 budget_steps: int | None = None,
                 episode_steps: Callable[[str], int] = task_episode_steps) -> list:
    """The sweeps of ``study`` on ``backend``: arms with the same task and overrides share one
    sweep (its methods run in one pool), in the order of their first arm."""
    groups: dict[tuple, list[Arm]] = {}
    for arm in study.arms:
        groups.setdefault((arm.task, json.dumps(arm.method_overrides, sort_keys=True)),
                          []).append(arm)
    out = []
    for (task, overrides), arms in groups.items():
        d = {"tasks": [task], "methods": [a.method for a in arms], "backends": [backend],
             "seeds": list(seeds),
             "train_episodes": episodes_per_run(study, task, budget_steps, episode_steps)}
        if json.loads(overrides):
            d["overrides"] = {"method": json.loads(overrides)}
        out.append(([a.label for a in arms], SweepSpec.from_dict(d)))
    return out


def run_study(study: Study, backend: str, out: Path | str, executor, *,
              seeds: Sequence[int] | None = None, budget_steps: int | None = None,
              reuse_stale: bool = False, progress=None, cell_fn: str | None = None,
              resolver=None, resolve_task: Callable[[str], str] | None = None,
              episode_steps: Callable[[str], int] = task_episode_steps,
              write_timing: bool = True) -> dict:
    """Run every arm's cells (resumable) into ``out/NAME/``, all arms in one pool, seed by seed;
    returns the timing, also written to ``out/NAME/timing-BACKEND.json``. Cells that fail get
    failed records (the sweep's rule); the table leaves them out and says so."""
    seeds = tuple(study.seeds if seeds is None else seeds)
    root = Path(out) / study.name
    kw = {} if cell_fn is None else {"cell_fn": cell_fn}
    if resolve_task is None:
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
    res = sweep_run.run_cells(cells, root, executor, progress=progress,
                              reuse_stale=reuse_stale, checkpoints=True, **kw)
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
    resolved spec (``spec_identity``: task, method and its whole config, protocol, engine,
    budget) and seed, and today's code or one checked equivalent to it (any code with
    ``reuse_stale``). The copy carries this study's
    request as its ``cell`` and ``extra.shared_from`` = ``{"study", "record", "cell"}`` (the
    source's directory, path and request); it is written atomically under the sweep's lock.
    Returns one ``{"cell", "from"}`` per shared record."""
    want = {}
    code = code_identity()
    for rc in cells:
        if record_status(root, rc, code)[0] == "missing":
            want.setdefault((rc.spec_id, rc.cell.seed), rc)
    if not want or not out.is_dir():
        return []
    found: dict[tuple, tuple[Path, dict]] = {}
    for other in sorted(out.iterdir()):
        if other == root or not other.is_dir() or other.name.startswith(".") \
                or other.name.endswith(CHECKPOINT_EVALS):
            continue
        for path, rec in iter_records(other):
            key = (spec_identity(rec["spec"]), rec["cell"]["seed"])
            if key in want and key not in found and \
                    (reuse_stale or is_current_code(rec, code)):
                found[key] = (path, rec)
    shared = []
    if not found:
        return shared
    with sweep_run.sweep_lock(root):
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
