"""Score tables computed from result records only.

``load_cells`` reads the records under a directory (skipping, and reporting, the ones that are
corrupt or whose run failed); ``score_table`` turns them into one ``Row`` per
(task, method, backend, training budget); ``to_markdown`` / ``write_csv`` / ``write_json``
present the rows. The statistics themselves live in ``resbench.stats``.

Per-seed score at a budget ``b`` (training episodes):

* learners: the ``success_rate`` of the curve point whose ``train_episodes == b``; a seed whose
  curve has no such point is left out of that budget's row (the row's ``n_seeds`` says how many
  seeds it has);
* non-learning methods (an empty ``curve``, e.g. ``promp``): the record's final ``success_rate``,
  the same at every budget.

Records of one (task, method, backend) must share their ``overrides`` (one configuration); they
may differ in ``cell.episodes`` (a seed run for 30 training episodes pools with one run for 50
at the budgets both reach). This assumes a learner's first b episodes do not depend on its total
budget (no schedule annealed over the total); give such runs different overrides.

Across seeds: IQM with a stratified-bootstrap 95 % CI (strata = tasks; a row holds one task, so
this is the ordinary bootstrap over seeds), mean ± sample standard deviation (ddof = 1), and the
probability of improvement over the baseline method on the same (task, backend) and budget.
"""

from __future__ import annotations

import csv
import io
import math
from collections import defaultdict
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Iterable, NamedTuple, Sequence

import numpy as np
from resbench.tasks.atomic import atomic_write

from . import stats
from .records import (
    RecordError,
    canonical_json,
    iter_records,
    load_record,
    write_json_atomic,
)

__all__ = ["Skipped", "Row", "load_cells", "seed_scores", "group_records", "score_table",
           "to_markdown", "write_csv", "write_json", "TABLE_SCHEMA"]

TABLE_SCHEMA = "resbench.score_table/1"


class Skipped(NamedTuple):
    """A record file left out of a table, and why."""

    path: Path
    """The file."""
    reason: str
    """What was wrong with it: the validation error, or the error of a failed run."""


def load_cells(root: Path | str) -> tuple[list[dict], list[Skipped]]:
    """Read every record under ``root``: ``(ok_records, skipped)``.

    ``ok_records`` are the valid records of runs that finished (``status == "ok"``), sorted by
    path. ``skipped`` lists every other ``*.json`` file that ``iter_records`` visits — corrupt,
    partial or off-schema files, and records of failed runs — with the reason, so the caller can
    report them (a table that silently drops failed seeds overstates a method).
    """
    root = Path(root)
    if not root.is_dir():
        raise FileNotFoundError(f"no results directory {root}: pass the --out directory of a run "
                                f"or sweep, which holds one JSON record per cell")
    ok: list[dict] = []
    skipped: list[Skipped] = []
    for path, rec in iter_records(root, include_failed=True):
        if rec is None:
            skipped.append(Skipped(path, _invalid_reason(path)))
        elif rec["status"] != "ok":
            err = rec.get("error") or {}
            skipped.append(Skipped(path, f"run failed: {err.get('type', 'error')}: "
                                         f"{err.get('message', '')}"))
        else:
            ok.append(rec)
    return ok, skipped


def _invalid_reason(path: Path) -> str:
    # iter_records yields an invalid file as (path, None) without the reason; ask again.
    try:
        load_record(path)
    except RecordError as e:
        return str(e)
    return f"{path}: invalid when listed, valid when re-read (was it being written?)"


@dataclass(frozen=True)
class Row:
    """Aggregate score of one (task, method, backend) configuration at one training budget."""

    task: str
    """Task id, e.g. ``block-insertion-v1``."""
    method: str
    """Method name."""
    backend: str
    """Physics engine."""
    budget: int
    """Training episodes at which the seeds were scored."""
    n_seeds: int
    """Seeds that have a score at this budget (those in the aggregate)."""
    iqm: float
    """Interquartile mean of the per-seed success rates (equals the mean for fewer than 4)."""
    iqm_ci_low: float
    """Lower end of the stratified-bootstrap percentile CI of the IQM."""
    iqm_ci_high: float
    """Upper end of that CI."""
    mean: float
    """Mean of the per-seed success rates."""
    std: float
    """Sample standard deviation (ddof = 1) across seeds; NaN with one seed."""
    baseline: str
    """The method this row is compared with."""
    baseline_seeds: int
    """Seeds of the baseline at this (task, backend, budget); 0 when it is absent."""
    poi: float
    """P(this method's seed beats a baseline seed) + ½ P(tie); NaN if no baseline or if this
    row is the baseline."""
    poi_ci_low: float
    """Lower end of the bootstrap percentile CI of ``poi`` (NaN where ``poi`` is)."""
    poi_ci_high: float
    """Upper end of that CI."""

    def to_dict(self) -> dict:
        """JSON-ready dict: NaN becomes ``None``."""
        return {k: (None if isinstance(v, float) and math.isnan(v) else v)
                for k, v in asdict(self).items()}


def seed_scores(records: Iterable[dict], budget: int | None,
                metric: str = "success_rate") -> dict[int, float]:
    """Per-seed ``metric`` of one configuration's records at ``budget`` training episodes.

    A record with an empty curve (a non-learning method) scores its top-level ``metric`` at
    every budget (``budget`` may then be ``None``); a learner scores its curve point with
    ``train_episodes == budget``, and a learner without such a point is left out. Raises
    ``ValueError`` on a seed that appears twice or a curve with two different values at the
    same budget.
    """
    out: dict[int, float] = {}
    seen: set[int] = set()
    for rec in records:
        seed = rec["cell"]["seed"]
        if seed in seen:
            raise ValueError(
                f"{_label(rec)}: seed {seed} appears in two records; keep one record per cell "
                f"(are two result directories mixed?)")
        seen.add(seed)
        if not rec["curve"]:
            value = _metric(rec, metric, where="record")
        else:
            pts = {_metric(c, metric, where="curve point") for c in rec["curve"]
                   if c["train_episodes"] == budget}
            if not pts:
                continue
            if len(pts) > 1:
                raise ValueError(
                    f"{_label(rec)} seed {seed}: curve has {len(pts)} different {metric} values "
                    f"at train_episodes={budget} ({sorted(pts)}); a curve lists each budget once")
            (value,) = pts
        out[seed] = value
    return out


def _metric(d: dict, metric: str, where: str) -> float:
    v = d.get(metric)
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        numeric = sorted(k for k, x in d.items()
                         if isinstance(x, (int, float)) and not isinstance(x, bool))
        raise ValueError(f"{where} has no finite numeric {metric!r} (got {v!r}); numeric fields "
                         f"there: {numeric}")
    return float(v)


def _label(rec: dict) -> str:
    c = rec["cell"]
    return f"{c['task']}/{c['method']}/{c['backend']}"


def group_records(records: Iterable[dict]) -> dict[tuple[str, str, str], list[dict]]:
    """Group ok records by ``(task, method, backend)``, checking each group is one config.

    Records that differ only in their episode budget (``cell.episodes``, e.g. one seed run for
    30 training episodes and another for 50) are pooled: each budget's row then uses the seeds
    whose curve reaches it. Records with different ``overrides`` are different configurations
    and are refused (``ValueError``): filter the records first. A record whose run failed is
    refused too.
    """
    groups: dict[tuple[str, str, str], list[dict]] = defaultdict(list)
    for rec in records:
        if rec.get("status") != "ok":
            raise ValueError(f"{_label(rec)} seed {rec['cell']['seed']}: status "
                             f"{rec.get('status')!r}; tables take ok records (see load_cells)")
        c = rec["cell"]
        groups[(c["task"], c["method"], c["backend"])].append(rec)
    for key, recs in groups.items():
        configs = sorted({canonical_json(r["cell"]["overrides"]) for r in recs})
        if len(configs) > 1:
            raise ValueError(
                f"{'/'.join(key)} has records of {len(configs)} configurations (overrides "
                f"{', '.join(configs)}); pass the records of one configuration per "
                f"(task, method, backend), e.g. by keeping one sweep's results directory")
    return dict(groups)


def score_table(records: Iterable[dict], budgets: Sequence[int] = (10, 20, 30, 40, 50),
                baseline: str = "promp", rng_seed: int = 0, reps: int = 2000,
                confidence: float = 0.95) -> list[Row]:
    """One ``Row`` per (task, method, backend, budget) that has at least one scored seed.

    Args:
        records: ok records (``load_cells(root)[0]``); one configuration per
            (task, method, backend).
        budgets: training-episode budgets to score.
        baseline: method that ``poi`` compares each row with, on the same (task, backend,
            budget); rows are produced whether or not it is present.
        rng_seed: root seed of the bootstrap; each row's stream derives from it and the row's
            identity (``stats.derive_seed``), so a row's CI does not change when other records
            are added to the table.
        reps: bootstrap resamples per interval.
        confidence: CI coverage.

    Rows are sorted by task, backend, method, budget.
    """
    budgets = tuple(budgets)
    if not budgets or any(isinstance(b, bool) or not isinstance(b, (int, np.integer))
                          or b < 0 for b in budgets):
        raise ValueError(f"budgets must be non-negative integers (training episodes), "
                         f"got {budgets!r}")
    groups = group_records(records)
    scores = {(key, b): seed_scores(recs, b) for key, recs in groups.items() for b in budgets}
    rows: list[Row] = []
    for (task, method, backend) in sorted(groups, key=lambda k: (k[0], k[2], k[1])):
        for b in budgets:
            s = scores[((task, method, backend), b)]
            if not s:
                continue
            x = np.array([s[k] for k in sorted(s)])[:, None]      # (seeds, 1 task)
            base = scores.get(((task, baseline, backend), b), {})
            y = np.array([base[k] for k in sorted(base)])[:, None]
            ss_iqm, ss_poi = stats.derive_seed(rng_seed, task, method, backend, b).spawn(2)
            lo, hi = stats.stratified_bootstrap_ci(x, stats.iqm, np.random.default_rng(ss_iqm),
                                                   reps=reps, confidence=confidence)
            if base and method != baseline:
                poi = stats.probability_of_improvement(x, y)
                plo, phi = stats.probability_of_improvement_ci(
                    x, y, np.random.default_rng(ss_poi), reps=reps, confidence=confidence)
            else:
                poi = plo = phi = math.nan
            rows.append(Row(
                task=task, method=method, backend=backend, budget=int(b), n_seeds=len(s),
                iqm=stats.iqm(x), iqm_ci_low=lo, iqm_ci_high=hi, mean=stats.mean(x),
                std=float(np.std(x, ddof=1)) if len(s) > 1 else math.nan,
                baseline=baseline, baseline_seeds=len(base), poi=poi, poi_ci_low=plo,
                poi_ci_high=phi))
    return rows


# ---------------------------------------------------------------------------------------------
# Presentation and files


def _f(v: float, nd: int = 2) -> str:
    return "—" if v is None or math.isnan(v) else f"{v:.{nd}f}"


def to_markdown(rows: Sequence[Row]) -> str:
    """A GitHub-flavoured Markdown table of ``rows`` (success rates in [0, 1])."""
    base = sorted({r.baseline for r in rows})
    poi_head = f"P(> {base[0]}) [95% CI]" if len(base) == 1 else "P(> baseline) [95% CI]"
    head = ["task", "method", "backend", "budget", "n", "IQM [95% CI]", "mean ± std", poi_head]
    lines = ["| " + " | ".join(head) + " |", "|" + "|".join(["---"] * 3 + ["---:"] * 5) + "|"]
    for r in rows:
        poi = "—" if math.isnan(r.poi) else \
            f"{_f(r.poi)} [{_f(r.poi_ci_low)}, {_f(r.poi_ci_high)}]"
        lines.append("| " + " | ".join([
            r.task, r.method, r.backend, str(r.budget), str(r.n_seeds),
            f"{_f(r.iqm)} [{_f(r.iqm_ci_low)}, {_f(r.iqm_ci_high)}]",
            f"{_f(r.mean)} ± {_f(r.std)}", poi]) + " |")
    return "\n".join(lines) + "\n"


def write_csv(rows: Sequence[Row], path: Path | str) -> Path:
    """Write ``rows`` as CSV (one column per ``Row`` field, NaN as empty) atomically."""
    path = Path(path)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow([f.name for f in fields(Row)])
    for r in rows:
        w.writerow(["" if v is None else v for v in r.to_dict().values()])
    with atomic_write(path, newline="") as f:
        f.write(buf.getvalue())
    return path


def write_json(rows: Sequence[Row], path: Path | str) -> Path:
    """Write ``{"schema": TABLE_SCHEMA, "rows": [...]}`` atomically (NaN as ``null``)."""
    return write_json_atomic(path, {"schema": TABLE_SCHEMA, "rows": [r.to_dict() for r in rows]})
