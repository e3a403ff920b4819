"""``benchmark bench solver-iterations TASK --backend B --learner``: the second half of the rule
that picks each task × engine's solver iterations — whether the learner is worse at a candidate
count.

The rule (``results/README.md``; the first half is ``resbench.bench.solver_iterations``): a
task × engine takes the fewest iterations at which (1) the teacher keeps all its outcomes and
(2) the learner's outcome is not worse, paired on ≥ 3 seeds no study uses. This module runs (2):

- per seed of ``seeds`` (default 100–102; the studies use 0–9) one residual-PPO cell at today's
  count (the task's default config, no override) and one per candidate count
  (``--set task.<engine>_solver_iterations=N``), each at the studies' budget (200k env steps),
  sealed like any record (``run_sealed``) and kept under ``records``: a cell with a record of
  the same resolved spec is not run again, so an interrupted measurement resumes; the records
  of ``benchmark run`` with the same seeds, budget and override are the same cells;
- per record the prior alone (the run's frozen BC policy) scored on the same 50 held-out
  episodes at the same count (``benchmark eval``'s machinery), beside the final policy's
  success; block insertion's learner is residual SAC with the variance gate at its study's 50
  episodes instead (``LEARNERS``), and its prior alone the ``promp`` cell at the same count;
- per candidate the paired differences (candidate − today's) of both, their mean and the
  bootstrap CI over seeds, and the verdict: **not worse** when both means are ≥ −
  ``NOT_WORSE_MARGIN``.

Why a margin on the mean and not a CI bound: at 3 seeds the paired differences of one
configuration spread by 0.13–0.27 (study 6), so a 95 % CI is ±0.2–0.4 wide and a
non-inferiority bound would refuse every candidate whatever the physics; the CI is stated beside
the verdict so a reader sees how little 3 seeds settle. The margin, 0.05, is the largest
published gap between the uncertainty study's arms: a change of physics may not move the learner
by more than the effect the suite exists to detect.

The result is written atomically to ``out`` after each run, and is rebuilt from the records, so
rerunning the command finishes an interrupted measurement.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from resbench.cell import Cell, ResolvedCell, resolve_cell, spec_identity
from resbench.results import power
from resbench.results.records import load_record, record_path, write_json_atomic

LEARNER_METHOD = "residual-ppo"
"""The hand tasks' learner (the studies' budget, ``BUDGET_STEPS``)."""
LEARNERS = {"block-insertion-v1": ("residual-variance-gate", 50, "promp")}
"""Tasks whose learner is another: ``(method, training episodes, the prior's method)`` — block
insertion's is residual SAC with the variance gate at its study's 50 episodes, over the ProMP,
whose score alone is its ``promp`` cell at the same count."""
LEARNER_SEEDS = (100, 101, 102)
"""Seeds no study uses (the studies' are 0–9)."""
BUDGET_STEPS = 200_000
"""The studies' budget per run (env steps)."""
NOT_WORSE_MARGIN = 0.05
"""Largest mean paired drop (success, absolute) that still counts as not worse (docstring)."""


def learner_of(task: str) -> tuple[str, int | None, str | None]:
    """``(method, training episodes or None for the studies' budget, prior method or None for
    residual PPO's own saved prior)`` of ``task``'s learner half."""
    from resbench.tasks.registry import resolve
    return LEARNERS.get(resolve(task).id, (LEARNER_METHOD, None, None))


def learner_cells(task: str, backend: str, candidates: Sequence[int], seeds: Sequence[int],
                  episodes: int, method: str = LEARNER_METHOD
                  ) -> dict[tuple[int, int], ResolvedCell]:
    """``(count, seed) → resolved cell`` of ``method``: count 0 is today's (no override), the
    others set ``task.<backend>_solver_iterations``."""
    field = f"{backend}_solver_iterations"
    out = {}
    for seed in seeds:
        for n in (0, *candidates):
            overrides = {"task": {field: int(n)}} if n else {}
            out[(int(n), int(seed))] = resolve_cell(Cell(
                task=task, method=method, backend=backend, seed=int(seed),
                train_episodes=episodes, overrides=overrides))
    return out


def _kept(records: Path, rc: ResolvedCell) -> tuple[dict, Path] | tuple[None, None]:
    """The record of ``rc`` under ``records`` when it is of the same resolved spec (whatever
    code made it: the pair's two records are compared, and each names its code) with its path;
    else ``(None, None)``.
    Today's count is also found as the cell that sets it explicitly to 0 (``benchmark run
    --set task.<engine>_solver_iterations=0``: another cell key, the same spec identity)."""
    cells = [rc.cell]
    if not rc.cell.overrides:
        field = f"{rc.cell.backend}_solver_iterations"
        cells.append(dataclasses.replace(rc.cell, overrides={"task": {field: 0}}))
    for cell in cells:
        path = record_path(records, cell)
        try:
            rec = load_record(path)
        except Exception:
            continue
        if rec.get("status") == "ok" and spec_identity(rec["spec"]) == rc.spec_id:
            return rec, path
    return None, None


def _prior_alone(rec: dict, rc: ResolvedCell, evals: Path, workers: int) -> float | None:
    """The run's frozen prior scored on the record's 50 held-out episodes at the record's task
    config (``benchmark eval``'s machinery, over ``workers`` env processes; the eval record is
    kept under ``evals`` and reused), or None when the run's checkpoint folder is gone."""
    from resbench.evaluate import locate_policy, resolve_eval_cell, run_eval
    ckpt = rec.get("extra", {}).get("checkpoint")
    prior = Path(ckpt) / "prior" if ckpt else None
    if prior is None or not (prior / "policy.json").is_file():
        return None
    task_over = rc.cell.overrides.get("task")
    ref = locate_policy(str(prior))
    erc = resolve_eval_cell(rc.cell.task, rc.cell.backend, rc.cell.seed, ref,
                            f"prior.{rc.cell.key_hash}", {"task": task_over} if task_over else {})
    path = record_path(evals, erc.cell)
    try:
        old = load_record(path)
        if spec_identity(old["spec"]) == erc.spec_id:
            return float(old["success_rate"])
    except Exception:                                    # missing or unreadable: score it
        pass
    ev = run_eval(erc, ref, workers=workers)
    write_json_atomic(path, ev)
    return float(ev["success_rate"])


def verdict(per_seed: dict[int, dict[int, dict]], candidates: Sequence[int],
            seeds: Sequence[int] | None = None, rng_seed: int = 0) -> dict:
    """Per candidate count, from ``per_seed[count][seed] = {"final": x, "prior": y}``: the
    paired differences from count 0 of the final success and of the prior alone, their means
    and 95 % bootstrap CIs, and ``not_worse`` (both means ≥ −``NOT_WORSE_MARGIN``; None until
    every seed of ``seeds`` — default those of count 0 — has both numbers at both counts)."""
    out = {}
    ref = per_seed.get(0, {})
    for n in candidates:
        row: dict = {}
        cand = per_seed.get(n, {})
        want = set(ref) if seeds is None else set(seeds)
        complete = bool(want) and set(cand) == set(ref) == want and all(
            v.get(k) is not None for d in (ref, cand) for v in d.values()
            for k in ("final", "prior"))
        for what in ("final", "prior"):
            x = {s: v[what] for s, v in cand.items() if v.get(what) is not None}
            y = {s: v[what] for s, v in ref.items() if v.get(what) is not None}
            seeds, d = power.paired_differences(x, y)
            if not seeds:
                row[what] = None
                continue
            mean, lo, hi = power.paired_mean_ci(
                d, np.random.default_rng([rng_seed, n, len(what)]))
            sd = float(np.std(d, ddof=1)) if len(d) > 1 else None    # JSON: no NaN
            row[what] = {"seeds": seeds, "differences": d.tolist(), "mean": mean,
                         "ci_low": lo, "ci_high": hi, "sd": sd,
                         "mdd_80": None if sd is None else
                         power.minimum_detectable_difference(sd, len(seeds))}
        row["not_worse"] = None if not complete else bool(   # 1e-9: rates are k / 50 in floats
            row["final"]["mean"] >= -NOT_WORSE_MARGIN - 1e-9
            and row["prior"]["mean"] >= -NOT_WORSE_MARGIN - 1e-9)
        out[str(n)] = row
    return out


def measure(task: str, backend: str, candidates: Sequence[int], records: Path | str,
            out: Path | str, seeds: Sequence[int] = LEARNER_SEEDS,
            episodes: int | None = None, run: Callable | None = None, eval_workers: int = 2,
            run_missing: bool = True, say: Callable[[str], None] = print) -> dict:
    """The learner half of the rule (module docstring), written to ``out`` (JSON). ``run``
    (default ``run_sealed``) makes a missing record, unless ``run_missing`` is False (then the
    result holds the records there are, and says which are missing); the priors are scored
    over ``eval_workers`` env processes."""
    from resbench.runner import work_dir_for
    from resbench.studies.run import task_episode_steps
    if run is None:
        from resbench.results.fingerprint import run_sealed as run
    records, out = Path(records), Path(out)
    method, own_episodes, prior_method = learner_of(task)
    if episodes is None:
        episodes = own_episodes or math.ceil(BUDGET_STEPS / task_episode_steps(task))
    cells = learner_cells(task, backend, candidates, seeds, episodes, method)
    priors = learner_cells(task, backend, candidates, seeds, 0, prior_method) \
        if prior_method else {}
    result = {"task": cells[(0, seeds[0])].cell.task, "backend": backend,
              "method": method, "prior_method": prior_method, "seeds": list(seeds),
              "train_episodes": episodes,
              "candidates": list(candidates), "margin": NOT_WORSE_MARGIN, "records": {}}
    per_seed: dict[int, dict[int, dict]] = {}
    evals = records / "prior-evals"
    for (n, seed), rc in cells.items():
        rec, path = _kept(records, rc)
        if rec is None and not run_missing:
            result.setdefault("missing", []).append(f"{n}/{seed}")
            say(f"{backend} {task} seed {seed} at {n or 'today'}'s iterations: no record yet")
            continue
        if rec is None:
            say(f"{backend} {task} seed {seed} at {n or 'today'}'s iterations: running")
            rec = run(rc, work_dir=work_dir_for(records, rc))
            rec.pop("_policy", None)
            path = write_json_atomic(record_path(records, rc.cell), rec)
        if prior_method:                      # the prior is a method of its own: its cell
            prec, _ = _kept(records, priors[(n, seed)])
            if prec is None and run_missing:
                prec = run(priors[(n, seed)], work_dir=work_dir_for(records, priors[(n, seed)]))
                prec.pop("_policy", None)
                write_json_atomic(record_path(records, priors[(n, seed)].cell), prec)
            prior = None if prec is None else float(prec["success_rate"])
        else:
            prior = _prior_alone(rec, rc, evals, eval_workers)
        per_seed.setdefault(n, {})[seed] = {"final": float(rec["success_rate"]), "prior": prior}
        result["records"][f"{n}/{seed}"] = {
            "path": str(path), "final": float(rec["success_rate"]),
            "prior_alone": prior, "wall_time_s": rec.get("wall_time_s"),
            "train_success_rate": rec.get("extra", {}).get("train_success_rate"),
            "source_hash": rec.get("code", {}).get("source_hash")}
        result["per_count"] = verdict(per_seed, candidates, seeds)
        write_json_atomic(out, result)
        say(f"{backend} {task} seed {seed} at {n or 'today'}'s iterations: final "
            f"{rec['success_rate']:.2f}, prior alone "
            f"{'-' if prior is None else f'{prior:.2f}'}")
    result["per_count"] = verdict(per_seed, candidates, seeds)
    passing = [n for n in candidates if result["per_count"][str(n)]["not_worse"]]
    result["fewest_passing_learner_rule"] = min(passing) if passing else None
    write_json_atomic(out, result)
    return result


def table(result: dict) -> list[str]:
    """Markdown lines: per count the per-seed final / prior-alone numbers and the paired
    differences from today's with their CIs."""
    seeds = result["seeds"]
    lines = [f"| {result['backend']} iterations | "
             + " | ".join(f"seed {s}: final / prior" for s in seeds)
             + " | Δ final [95 % CI] | Δ prior [95 % CI] | not worse (mean ≥ "
             f"−{result['margin']:.2f}) |", "|---|" + "---:|" * (len(seeds) + 3)]
    for n in (0, *result["candidates"]):
        cells = []
        for s in seeds:
            r = result["records"].get(f"{n}/{s}")
            cells.append("—" if r is None else f"{r['final']:.2f} / "
                         + ("—" if r["prior_alone"] is None else f"{r['prior_alone']:.2f}"))
        row = result.get("per_count", {}).get(str(n)) if n else None

        def ci(d):
            return "—" if not d else f"{d['mean']:+.2f} [{d['ci_low']:+.2f}, {d['ci_high']:+.2f}]"
        lines.append(f"| {n or 'today'} | " + " | ".join(cells) + " | "
                     + (" | ".join([ci(row["final"]), ci(row["prior"]),
                                    {None: "incomplete", True: "yes", False: "no"}[
                                        row["not_worse"]]]) if row else "— | — | —") + " |")
    return lines
