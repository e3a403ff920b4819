"""Score tables computed from result records only.

``load_cells`` reads the records under a directory (skipping, and reporting, the ones that are
corrupt or whose run failed); ``score_table`` turns them into one ``Row`` per
(task, method, backend, training budget); ``to_markdown`` / ``write_csv`` / ``write_json``
present the rows. The statistics live in ``resbench.results.stats``.

Per-seed score: the record's ``success_rate`` — the protocol's whole held-out evaluation set
after the training budget (``resbench.protocol``); curve points below the budget are for plots.

One row is one configuration: every record in it must have the same resolved spec
(``spec_identity``: task spec and config, method config, protocol, engine, budget — defaults
included; where the code lived is not part of it). Records that differ there are refused with
a ``TableError`` naming the difference, never pooled; so are two records of one seed. A row lists the commit(s) its records come from.
Cells of one method that ask for different overrides (e.g. the sweeps of several files, one
learner setting each, run into one directory) are different configurations by request: each
gets its own row, its method labelled with the overrides that set it apart,
``residual-variance-gate [method.gradient_steps=4]``; overrides they all share are left out, so
a run made entirely under ``--set task.clearance=0.003`` keeps bare names, and a row with no
overrides of its own keeps the bare name, which is what ``baseline`` names.

Across seeds: IQM with a stratified-bootstrap 95 % CI (strata = tasks; a row holds one task, so
this is the ordinary bootstrap over seeds), mean ± sample standard deviation (ddof = 1), and the
probability of improvement over the baseline method on the same (task, backend) — compared only
when both rows have the same task spec and protocol, i.e. were scored on the same episodes.
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections import defaultdict
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Iterable, NamedTuple, Sequence

import numpy as np

from resbench.cell import spec_identity
from resbench.results import stats
from resbench.results.hashing import short_hash
from resbench.results.records import RecordError, iter_records, load_record, write_json_atomic
from resbench.results.records import spec_difference
from resbench.core.atomic import atomic_write

TABLE_SCHEMA = "resbench.score_table/2"


class TableError(ValueError):
    """Records that cannot be put in one table as asked (mixed specs, duplicate seeds)."""


class Skipped(NamedTuple):
    """A record file left out of a table, and why."""

    path: Path
    """The file."""
    reason: str
    """What was wrong with it: the validation error, or the error of a failed run."""


def load_cells(root: Path | str) -> tuple[list[dict], list[Skipped]]:
    """Read every record under ``root``: ``(ok_records, skipped)``.

    ``skipped`` lists every other record file — corrupt, partial or off-schema files, and records
    of failed runs — with the reason, so the caller can report them (a table that silently drops
    failed seeds overstates a method).
    """
    root = Path(root)
    if not root.is_dir():
        raise FileNotFoundError(f"no results directory {root}: pass the --out directory of a run "
                                f"or sweep, which holds one JSON record per cell")
    ok: list[dict] = []
    skipped: list[Skipped] = []
    for path, rec in iter_records(root, include_failed=True):
        if rec is None:
            try:
                load_record(path)
                reason = "invalid when listed, valid when re-read (was it being written?)"
            except RecordError as e:
                reason = str(e)
            skipped.append(Skipped(path, reason))
        elif rec["status"] != "ok":
            err = rec.get("error") or {}
            skipped.append(Skipped(path, f"run failed: {err.get('type', 'error')}: "
                                         f"{err.get('message', '')}"))
        else:
            ok.append(rec)
    return ok, skipped


@dataclass(frozen=True)
class Row:
    """Aggregate score of one configuration (task, method, backend, budget) across seeds."""

    task: str
    """Task id, e.g. ``block-insertion-v1``."""
    method: str
    """Method name; where the method's cells in the table ask for different overrides, followed
    by the overrides that set this row apart (``group_records``)."""
    backend: str
    """Physics engine."""
    budget: int
    """Training episodes before scoring (0 for fixed methods)."""
    n_seeds: int
    """Seeds in the aggregate."""
    eval_episodes: int
    """Evaluation episodes per seed (the protocol's set)."""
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
    """Seeds of the baseline on the same (task, backend); 0 when it is absent."""
    poi: float
    """P(this method's seed beats a baseline seed) + ½ P(tie); NaN if no baseline or if this
    row is the baseline."""
    poi_ci_low: float
    """Lower end of the bootstrap percentile CI of ``poi`` (NaN where ``poi`` is)."""
    poi_ci_high: float
    """Upper end of that CI."""
    spec_hash: str
    """The resolved spec all the row's records share."""
    protocol: str
    """Protocol name and version, e.g. ``resbench-eval/1``."""
    commits: str
    """Commit(s) the records come from (12 hex digits, ``+dirty`` for an uncommitted tree;
    comma-separated)."""

    def to_dict(self) -> dict:
        """JSON-ready dict: NaN becomes ``None``."""
        return {k: (None if isinstance(v, float) and math.isnan(v) else v)
                for k, v in asdict(self).items()}


def _label(key: tuple) -> str:
    return "/".join(str(k) for k in key)


def _commit(rec: dict) -> str:
    code = rec["code"]
    c = (code.get("git_commit") or "unknown")[:12]
    return c + ("+dirty" if code.get("git_dirty") else "")


def _flat_overrides(d: dict, prefix: str = "") -> list[str]:
    out = []
    for k in sorted(d):
        v = d[k]
        if isinstance(v, dict) and v:
            out += _flat_overrides(v, f"{prefix}{k}.")
        else:
            out.append(f"{prefix}{k}={json.dumps(v, separators=(',', ':'), sort_keys=True)}")
    return out


def group_records(records: Iterable[dict]) -> dict[tuple[str, str, str, int], list[dict]]:
    """Group ok records by (task, method, backend, budget) and, where the cells of one such
    (task, method, backend, budget) ask for different overrides, by their overrides too: those
    groups' method is labelled with the overrides that set them apart (``method [key=value,
    ...]``; overrides that all of them share are left out, and one with none of its own keeps
    the bare name). Each group must be one resolved spec with each seed once (``TableError``
    otherwise)."""
    by_request: dict[tuple, dict[tuple[str, ...], list[dict]]] = defaultdict(
        lambda: defaultdict(list))
    for rec in records:
        if rec.get("status") != "ok":
            raise TableError(f"{rec['cell']['key_hash']}: status {rec.get('status')!r}; tables "
                             f"take ok records (see load_cells)")
        c = rec["cell"]
        flat = tuple(_flat_overrides(c.get("overrides") or {}))
        by_request[(c["task"], c["method"], c["backend"], c["train_episodes"])][flat].append(rec)
    groups: dict[tuple[str, str, str, int], list[dict]] = {}
    for (task, method, backend, budget), sets in by_request.items():
        common = set.intersection(*(set(f) for f in sets))
        for flat, recs in sets.items():
            own = [item for item in flat if item not in common]
            groups[(task, method + (f" [{', '.join(own)}]" if own else ""), backend,
                    budget)] = recs
    for key, recs in groups.items():
        by_hash: dict[str, dict] = {}
        for r in recs:
            by_hash.setdefault(spec_identity(r["spec"]), r)
        if len(by_hash) > 1:
            a, b = list(by_hash.values())[:2]
            raise TableError(
                f"{_label(key)} has records of {len(by_hash)} resolved specs "
                f"({', '.join(sorted(by_hash))}), which are not pooled: "
                f"{spec_difference(a['spec'], b['spec'])}; keep one configuration per results "
                f"directory (rerun the stale cells, or pass another directory)")
        seeds = [r["cell"]["seed"] for r in recs]
        dup = sorted({s for s in seeds if seeds.count(s) > 1})
        if dup:
            raise TableError(f"{_label(key)}: seed(s) {dup} appear in two records; keep one "
                             f"record per cell (are two result directories mixed?)")
    return dict(groups)


def _scored_on(rec: dict) -> dict:
    """What fixes the episodes a record was scored on: the task spec and config, the protocol's
    version and its evaluation-set size (the seeds follow from these and the root seed)."""
    p = rec["spec"]["protocol"]
    return {"task": rec["spec"]["task"],
            "protocol": {"name": p["name"], "eval_episodes": p["eval_episodes"]}}


def _comparable(a: dict, b: dict) -> bool:
    """Whether two records were scored on the same episodes (``_scored_on``)."""
    return short_hash(_scored_on(a)) == short_hash(_scored_on(b))


def score_table(records: Iterable[dict], baseline: str = "promp", rng_seed: int = 0,
                reps: int = 2000, confidence: float = 0.95) -> list[Row]:
    """One ``Row`` per (task, method, backend, budget), sorted by task, backend, method, budget.

    Args:
        records: ok records (``load_cells(root)[0]``).
        baseline: method that ``poi`` compares each row with on the same (task, backend).
        rng_seed: root seed of the bootstrap; each row's stream derives from it and the row's
            identity (``stats.derive_seed``), so a row's CI does not change when other records
            are added to the table.
        reps: bootstrap resamples per interval.
        confidence: CI coverage.

    Raises ``TableError`` for records that cannot share a row, and when a baseline row exists
    but was scored on other episodes (another task spec or protocol) than a row compared to it.
    """
    groups = group_records(records)
    rows: list[Row] = []
    for key in sorted(groups, key=lambda k: (k[0], k[2], k[1], k[3])):
        task, method, backend, budget = key
        recs = sorted(groups[key], key=lambda r: r["cell"]["seed"])
        x = np.array([r["success_rate"] for r in recs])[:, None]      # (seeds, 1 task)
        base_keys = [k for k in groups if k[0] == task and k[1] == baseline and k[2] == backend]
        if len(base_keys) > 1:
            raise TableError(f"baseline {baseline} has rows at several budgets on "
                             f"{task}/{backend}: {sorted(k[3] for k in base_keys)}")
        base = sorted(groups[base_keys[0]], key=lambda r: r["cell"]["seed"]) if base_keys else []
        if base and not _comparable(recs[0], base[0]):
            raise TableError(
                f"{_label(key)} and its baseline {baseline} were scored on different episodes "
                f"({spec_difference(_scored_on(base[0]), _scored_on(recs[0]))}); compare records "
                f"made under one protocol and task spec")
        ss_iqm, ss_poi = stats.derive_seed(rng_seed, task, method, backend, budget).spawn(2)
        lo, hi = stats.stratified_bootstrap_ci(x, stats.iqm, np.random.default_rng(ss_iqm),
                                               reps=reps, confidence=confidence)
        if base and method != baseline:
            y = np.array([r["success_rate"] for r in base])[:, None]
            poi = stats.probability_of_improvement(x, y)
            plo, phi = stats.probability_of_improvement_ci(
                x, y, np.random.default_rng(ss_poi), reps=reps, confidence=confidence)
        else:
            poi = plo = phi = math.nan
        rows.append(Row(
            task=task, method=method, backend=backend, budget=int(budget), n_seeds=len(recs),
            eval_episodes=len(recs[0]["episodes"]),
            iqm=stats.iqm(x), iqm_ci_low=lo, iqm_ci_high=hi, mean=stats.mean(x),
            std=float(np.std(x, ddof=1)) if len(recs) > 1 else math.nan,
            baseline=baseline, baseline_seeds=len(base), poi=poi, poi_ci_low=plo,
            poi_ci_high=phi, spec_hash=recs[0]["spec_hash"],
            protocol=recs[0]["spec"]["protocol"]["name"],
            commits=",".join(sorted({_commit(r) for r in recs}))))
    return rows


# ---------------------------------------------------------------------------------------------
# Presentation and files


def _f(v: float, nd: int = 2) -> str:
    return "—" if v is None or math.isnan(v) else f"{v:.{nd}f}"


def to_markdown(rows: Sequence[Row]) -> str:
    """A GitHub-flavoured Markdown table of ``rows`` (success rates in [0, 1])."""
    base = sorted({r.baseline for r in rows})
    poi_head = f"P(> {base[0]}) [95% CI]" if len(base) == 1 else "P(> baseline) [95% CI]"
    head = ["task", "method", "backend", "budget", "seeds × eps", "IQM [95% CI]", "mean ± std",
            poi_head, "protocol", "commit"]
    lines = ["| " + " | ".join(head) + " |",
             "|" + "|".join(["---"] * 3 + ["---:"] * 5 + ["---"] * 2) + "|"]
    for r in rows:
        poi = "—" if math.isnan(r.poi) else \
            f"{_f(r.poi)} [{_f(r.poi_ci_low)}, {_f(r.poi_ci_high)}]"
        lines.append("| " + " | ".join([
            r.task, r.method, r.backend, str(r.budget), f"{r.n_seeds} × {r.eval_episodes}",
            f"{_f(r.iqm)} [{_f(r.iqm_ci_low)}, {_f(r.iqm_ci_high)}]",
            f"{_f(r.mean)} ± {_f(r.std)}", poi, r.protocol, r.commits]) + " |")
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
