"""The robustness study's table and figure, from its evaluation records only
(``analyses.robustness`` runs them).

Per task × engine, one row per arm × perturbation: the success over seeds as IQM with a
stratified-bootstrap 95 % CI (``resbench.results.stats``), the paired drop from nominal —
perturbed − nominal, seed by seed, the same policy on the same held-out episodes — with its
bootstrap CI (``resbench.results.power.paired_mean_ci``), and for block insertion the median
final position and lateral error over the pooled episodes (``analyses.precision``). A nominal
row also says on how many seeds the re-scored nominal matched the source record's outcomes
episode by episode (the check that the saved policy is the one its study scored).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from resbench.core.atomic import atomic_write
from resbench.provenance import code_identity
from resbench.results import power, stats
from resbench.results.records import is_current_code
from resbench.results.tables import _f, load_cells
from resbench.studies.analyses.precision import final_errors
from resbench.studies.analyses.robustness import (ENGINES, EVALS, _runs, _sources, eval_name)
from resbench.studies.catalogue import Arm, Study
from resbench.studies.perturbations import NOMINAL, PERTURBATION_SET_VERSION, perturbations_of
from resbench.studies.steps import MissingRecords, StudyRequest

PRECISION_TASKS = ("block-insertion-v1",)
"""Tasks whose rows also give the median final position / lateral error (mm)."""


def _eval_episodes(rec: dict) -> int:
    return int(rec["spec"]["protocol"]["eval_episodes"])


def _of_arm(rec: dict, arm: Arm, names: set[str]) -> bool:
    """Whether eval record ``rec`` scores a run of ``arm``: a saved policy's (its method name
    one of ``names``, ``robustness.eval_name`` of the arm's runs; any ``<method>@`` name where
    the runs' records are not here), or the fixed method's own cell."""
    m = rec["cell"]["method"]
    if rec["cell"]["task"] != arm.task:
        return False
    if m == arm.method:
        return rec["cell"]["overrides"].get("method", {}) == arm.method_overrides
    return m in names if names else m.startswith(f"{arm.method}@")


def robustness_rows(study: Study, out: Path | str, backend: str,
                    eval_episodes: int | None = None, rng_seed: int = 0, reps: int = 2000,
                    ) -> tuple[list[dict], list[str]]:
    """``(rows, notes)`` of ``backend`` from ``OUT/NAME/evals`` (records of ``eval_episodes``
    episodes each; None: the protocol's 50)."""
    out = Path(out)
    root = out / study.name / EVALS
    if not root.is_dir():
        return [], [f"no evaluation records under {root}"]
    n_eval = 50 if eval_episodes is None else eval_episodes
    records, skipped = load_cells(root)
    notes = [f"left out {p}: {why}" for p, why in skipped]
    records = [r for r in records if r["cell"]["backend"] == backend
               and _eval_episodes(r) == n_eval]
    code = code_identity()
    rows = []
    for source, arms in _sources(study, backend):
        for arm in arms:
            runs = {r["cell"]["seed"]: r for r in _runs(source, arm, backend, out,
                                                        set(source.seeds) | {
                                                            r["cell"]["seed"] for r in records})}
            names = {eval_name(r) for r in runs.values() if r.get("extra", {}).get("checkpoint")}
            mine = [r for r in records if _of_arm(r, arm, names)]
            if not mine:
                continue
            nominal = None
            for p in perturbations_of(arm.task):
                recs = sorted((r for r in mine if r["cell"]["overrides"].get("task", {}) == p.task),
                              key=lambda r: r["cell"]["seed"])
                if not recs:
                    continue
                row = _row(study, arm, p, backend, recs, rng_seed, reps)
                row["other_code"] = sum(not is_current_code(r, code) for r in recs)
                if p.name == NOMINAL:
                    nominal = row
                    row["matches_source"] = _matches_source(recs, runs, n_eval)
                elif nominal is not None:
                    _paired_drop(row, nominal, study, backend, rng_seed, reps)
                rows.append(row)
            if nominal is None:
                notes.append(f"{arm.label} on {backend}: no nominal evaluation, so no drops")
    return rows, notes


def _row(study: Study, arm: Arm, p, backend: str, recs: list[dict], rng_seed: int,
         reps: int) -> dict:
    x = np.array([r["success_rate"] for r in recs])[:, None]
    ss = stats.derive_seed(rng_seed, study.name, arm.label, backend, p.name)
    lo, hi = stats.stratified_bootstrap_ci(x, stats.iqm, np.random.default_rng(ss), reps=reps)
    row = {"task": arm.task, "arm": arm.label, "method": arm.method, "backend": backend,
           "perturbation": p.name, "about": p.about, "overrides": p.task,
           "seeds": [r["cell"]["seed"] for r in recs], "per_seed": x[:, 0].tolist(),
           "episodes": len(recs[0]["episodes"]), "iqm": stats.iqm(x), "ci_low": lo,
           "ci_high": hi, "mean": stats.mean(x)}
    if arm.task in PRECISION_TASKS:
        errs = [final_errors(r) for r in recs]
        row["median_pos_error_mm"] = float(np.median(np.concatenate(
            [e["pos_error_mm"] for e in errs])))
        row["median_lateral_mm"] = float(np.median(np.concatenate(
            [e["lateral_mm"] for e in errs])))
    return row


def _paired_drop(row: dict, nominal: dict, study: Study, backend: str, rng_seed: int,
                 reps: int) -> None:
    seeds, d = power.paired_differences(dict(zip(row["seeds"], row["per_seed"])),
                                        dict(zip(nominal["seeds"], nominal["per_seed"])))
    if not seeds:
        return
    ss = stats.derive_seed(rng_seed, study.name, row["arm"], backend, row["perturbation"],
                           "drop")
    mean, lo, hi = power.paired_mean_ci(d, np.random.default_rng(ss), reps)
    row.update({"paired_seeds": seeds, "drop": mean, "drop_ci_low": lo, "drop_ci_high": hi})


def _matches_source(recs: list[dict], runs: dict, n: int) -> dict:
    """On how many seeds the nominal evaluation's outcomes (seed, success of each episode)
    are the source record's first ``n``; ``checked`` counts the seeds whose source record is
    here."""
    same = checked = 0
    for r in recs:
        src = runs.get(r["cell"]["seed"])
        if src is None or len(src["episodes"]) < n:
            continue
        checked += 1
        a = [(e["seed"], bool(e["success"])) for e in r["episodes"]]
        b = [(e["seed"], bool(e["success"])) for e in src["episodes"][:n]]
        same += a == b
    return {"same": same, "checked": checked}


def _ci(r: dict, k: str = "iqm", lo: str = "ci_low", hi: str = "ci_high", sign: str = "") -> str:
    return f"{r[k]:{sign}.2f} [{r[lo]:{sign}.2f}, {r[hi]:{sign}.2f}]"


def to_markdown(rows: list[dict], notes: list[str], backend: str, episodes: int) -> str:
    """The rows as markdown: per task, one line per arm × perturbation, then the drops as a
    method × perturbation matrix."""
    lines = [f"**Robustness on {backend}** — trained policies scored without retraining on "
             f"{episodes} held-out episodes per seed under the perturbation set version "
             f"{PERTURBATION_SET_VERSION} (`resbench.studies.perturbations`); success IQM "
             f"[95 % CI] over seeds, Δ = perturbed − nominal paired on seeds [95 % CI].", ""]
    for task in dict.fromkeys(r["task"] for r in rows):
        mine = [r for r in rows if r["task"] == task]
        prec = task in PRECISION_TASKS
        lines += [f"*{task}*", "",
                  "| arm | perturbation | seeds | success IQM [95 % CI] | Δ from nominal "
                  "[95 % CI] |" + (" median final error / lateral (mm) |" if prec else ""),
                  "|---|---|---:|---:|---:|" + ("---:|" if prec else "")]
        for r in mine:
            drop = _ci(r, "drop", "drop_ci_low", "drop_ci_high", "+") if "drop" in r else "—"
            if r["perturbation"] == NOMINAL and r.get("matches_source", {}).get("checked"):
                m = r["matches_source"]
                drop = f"(= source record on {m['same']}/{m['checked']} seeds)"
            cols = [r["arm"], r["perturbation"], str(len(r["seeds"])), _ci(r), drop]
            if prec:
                cols.append(f"{r['median_pos_error_mm']:.1f} / {r['median_lateral_mm']:.1f}")
            lines.append("| " + " | ".join(cols) + " |")
        names = list(dict.fromkeys(r["perturbation"] for r in mine if r["perturbation"]
                                   != NOMINAL))
        arms = list(dict.fromkeys(r["arm"] for r in mine))
        by = {(r["arm"], r["perturbation"]): r for r in mine}
        lines += ["", "Δ from nominal (mean over paired seeds):", "",
                  "| arm | nominal | " + " | ".join(names) + " |",
                  "|---|---:|" + "---:|" * len(names)]
        for a in arms:
            nom = by.get((a, NOMINAL))
            cells = [_f(nom["mean"]) if nom else "—"]
            cells += [f"{by[(a, n)]['drop']:+.2f}" if "drop" in by.get((a, n), {}) else "—"
                      for n in names]
            lines.append(f"| {a} | " + " | ".join(cells) + " |")
        lines.append("")
    other = sum(r.get("other_code", 0) for r in rows)
    if other:
        notes = [*notes, f"{other} evaluation records were made by other code than today's "
                         f"(judged by their spec, as the transfer study's)"]
    lines += [f"- {n}" for n in notes]
    return "\n".join(lines).rstrip() + "\n"


def plot_robustness(rows: list[dict], path: Path | str) -> Path:
    """One panel per task × engine: per perturbation (x), each arm's success IQM with its
    95 % CI (one colour per arm), nominal first."""
    from matplotlib.figure import Figure
    panels = list(dict.fromkeys((r["task"], r["backend"]) for r in rows))
    fig = Figure(figsize=(7.5, 3.4 * len(panels)), layout="constrained")
    axes = fig.subplots(len(panels), 1, squeeze=False)[:, 0]
    for ax, (task, backend) in zip(axes, panels):
        mine = [r for r in rows if (r["task"], r["backend"]) == (task, backend)]
        names = list(dict.fromkeys(r["perturbation"] for r in mine))
        arms = list(dict.fromkeys(r["arm"] for r in mine))
        width = 0.8 / max(1, len(arms))
        for k, arm in enumerate(arms):
            pts = [(names.index(r["perturbation"]), r) for r in mine if r["arm"] == arm]
            xs = [i - 0.4 + width * (k + 0.5) for i, _ in pts]
            ys = [r["iqm"] for _, r in pts]
            err = [[r["iqm"] - r["ci_low"] for _, r in pts], [r["ci_high"] - r["iqm"]
                                                               for _, r in pts]]
            ax.errorbar(xs, ys, yerr=err, fmt="o", ms=4, capsize=2, color=f"C{k % 10}",
                        label=arm.split("/", 1)[-1])
        ax.axvline(0.5, color="grey", lw=0.8, ls="--")
        ax.set_xticks(range(len(names)), names, rotation=30, ha="right", fontsize="small")
        ax.set_ylim(-0.03, 1.03)
        ax.set_ylabel("success (IQM, 95 % CI)")
        ax.set_title(f"{task} — {backend}", fontsize="medium")
        ax.grid(alpha=0.3, axis="y")
        ax.legend(fontsize="x-small", loc="best")
    path = Path(path)
    with atomic_write(path, "wb") as f:
        fig.savefig(f, format="png", dpi=110)
    return path


def write_tables(study: Study, request: StudyRequest) -> tuple[str, str]:
    """``table-B.{md,json}`` for ``request.backend`` (every engine of the study with records
    where it is None) and ``robustness.png`` with every engine's rows; the markdown.
    ``MissingRecords`` where there is no evaluation record."""
    out = Path(request.out)
    backends = study.backends if request.backend is None else (request.backend,)
    dest = out / study.name
    episodes = 50 if request.eval_episodes is None else request.eval_episodes
    md, every = [], []
    for backend in backends:
        rows, notes = robustness_rows(study, out, backend, request.eval_episodes)
        if not rows:
            continue
        left = sorted({a.task for a in study.arms if backend not in
                       ENGINES.get(a.task, study.backends)})
        notes += [f"{t}: scored on {', '.join(ENGINES[t])} only" for t in left]
        text = to_markdown(rows, notes, backend, episodes)
        suffix = "" if request.eval_episodes is None else f"-{episodes}ep"
        with atomic_write(dest / f"table-{backend}{suffix}.md") as f:
            f.write(text)
        with atomic_write(dest / f"table-{backend}{suffix}.json") as f:
            json.dump({"study": study.name, "backend": backend, "eval_episodes": episodes,
                       "perturbation_set": PERTURBATION_SET_VERSION, "rows": rows,
                       "notes": notes}, f, indent=1)
        md.append(text)
        every += rows
    if not every:
        raise MissingRecords(f"no robustness evaluations of {episodes} episodes under "
                             f"{dest / EVALS}; run `benchmark study {study.name} --backend B "
                             f"--out {request.out}` first")
    suffix = "" if request.eval_episodes is None else f"-{episodes}ep"
    fig = plot_robustness(every, dest / f"robustness{suffix}.png")
    return "\n".join(md), f"tables and figure ({fig.name}) in {dest}"
