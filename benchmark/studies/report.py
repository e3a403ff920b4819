"""A study's table and figure, from its records only.

One row per arm: the study's score per seed (``scoring``: the last checkpoints on the whole
evaluation set, else on the curve subset, else the final policy's success), across seeds the
IQM with a stratified-bootstrap 95 % CI, mean ± std, and, against the study's baseline arm on
the same task, the probability of improvement with its CI (``resbench.results.stats``); beside
them the final policy's success on the whole evaluation set, the frozen prior's alone, and the
published number. ``write_outputs`` writes ``OUT/NAME/table-B.{md,json,csv}`` and
``OUT/NAME/NAME-B.png``.
"""

from __future__ import annotations

import csv
import io
import json
import math
from pathlib import Path
from typing import Callable

import numpy as np

from resbench.core.atomic import atomic_write
from resbench.results import power, stats
from resbench.results.tables import _f, load_cells
from resbench.studies.catalogue import Study
from resbench.studies.records import arm_records, record_key, records_of_arm
from resbench.studies.run import episodes_per_run, task_episode_steps
from resbench.studies.scoring import load_checkpoint_scores


def _score(rec: dict, full: dict | None = None) -> float:
    """The study's score of one record: the mean of its last checkpoints on the whole
    evaluation set where ``score_checkpoints`` has them (``full``), else on the curve subset
    (``extra.score_last_checkpoints``), else the final policy's success."""
    if full is not None and record_key(rec) in full:
        return float(full[record_key(rec)]["score"])
    s = rec.get("extra", {}).get("score_last_checkpoints")
    return float(rec["success_rate"] if s is None else s)


def _mean_prior(recs: list[dict], full: dict) -> float | None:
    """The mean success of the arm's frozen priors alone on the whole evaluation set (scored by
    ``score_checkpoints``), over the seeds that have it; None if none has."""
    v = [full[k].get("prior_success") for k in map(record_key, recs) if k in full]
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
                episode_steps: Callable[[str], int] = task_episode_steps,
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
        every = records_of_arm(arm, backend, records)
        if budget_steps is not None or study.train_episodes is not None:
            n_train = episodes_per_run(study, arm.task, budget_steps, episode_steps)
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
        on_full = sum(record_key(r) in full for r in recs)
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
                     "pairing": {r["cell"]["seed"]: r.get("extra", {}).get("pairing")
                                 for r in recs},
                     "published": None if arm.published is None else arm.published.success,
                     "poi": math.nan, "poi_ci_low": math.nan, "poi_ci_high": math.nan})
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
        _paired(study, rows, rng_seed, backend, reps, confidence)
    return rows, notes


def _paired(study: Study, rows: list[dict], rng_seed: int, backend: str, reps: int,
            confidence: float) -> None:
    """Each arm's paired difference from the study's baseline arm, seed by seed (the seeds
    both ran), with its bootstrap CI, the minimum detectable difference at 80 % power for
    those seeds and the seeds the published gap would need (``resbench.results.power``)."""
    base = next(r for r in rows if r["arm"] == study.baseline)
    y = dict(zip(base["seeds"], base["per_seed"]))
    for row in rows:
        if row is base or row["task"] != base["task"]:
            continue
        seeds, d = power.paired_differences(dict(zip(row["seeds"], row["per_seed"])), y)
        if not seeds:
            continue
        ss = stats.derive_seed(rng_seed, study.name, row["arm"], backend, "paired")
        mean, lo, hi = power.paired_mean_ci(d, np.random.default_rng(ss), reps, confidence)
        sd = float(np.std(d, ddof=1)) if len(d) > 1 else math.nan
        gap = None
        if isinstance(row["published"], (int, float)) and \
                isinstance(base["published"], (int, float)):
            gap = row["published"] - base["published"]
        row.update({"pairing_check": pairing_check(row["pairing"], base["pairing"], seeds),
                    "paired_seeds": seeds, "paired_diff": mean, "paired_ci_low": lo,
                    "paired_ci_high": hi, "paired_sd": sd,
                    "mdd_80": power.minimum_detectable_difference(sd, len(seeds)),
                    "published_gap": gap,
                    "seeds_for_published_gap": None if gap is None else
                    power.seeds_needed(gap, sd)})


PAIRED_PARTS = ("train_resets", "residual_init", "critic_init", "prior")
"""What the arms of a seed share (``extra.pairing`` of residual PPO's records): the training
resets, the residual's initial actor and critic, and the prior (shared only where the arms'
prior configs are the same: studies 1–5 vary the prior on purpose)."""


def pairing_check(arm: dict, base: dict, seeds: list) -> dict:
    """Per part of ``PAIRED_PARTS``: on how many of ``seeds`` the arm's record and the
    baseline's carry the same digest (``shared``), a different one (``differs``), or where either
    record predates ``extra.pairing`` (``unrecorded``)."""
    out = {}
    for part in PAIRED_PARTS:
        shared = differs = unrecorded = 0
        for s in seeds:
            a, b = arm.get(s), base.get(s)
            if not a or not b or part not in a or part not in b:
                unrecorded += 1
            elif a[part] == b[part]:
                shared += 1
            else:
                differs += 1
        out[part] = {"shared": shared, "differs": differs, "unrecorded": unrecorded}
    return out


def _pairing_text(check: dict | None) -> str:
    """``pairing_check`` in a table cell: the parts shared on every paired seed, then those
    that differ on some (k seeds) or are not recorded."""
    if not check:
        return "—"
    names = {"train_resets": "resets", "residual_init": "actor init",
             "critic_init": "critic init", "prior": "prior"}
    if all(c["unrecorded"] == sum(c.values()) for c in check.values()):
        return "not recorded"
    shared = [names[p] for p, c in check.items() if c["shared"] and not c["differs"]
              and not c["unrecorded"]]
    other = [f"{names[p]} differs on {c['differs']}" for p, c in check.items() if c["differs"]]
    other += [f"{names[p]} unrecorded on {c['unrecorded']}" for p, c in check.items()
              if c["unrecorded"] and not c["differs"] and c["shared"]]
    return ", ".join((["same " + " / ".join(shared)] if shared else []) + other)


def to_markdown(study: Study, rows: list[dict], notes: list[str]) -> str:
    """``study_table``'s rows and notes as markdown, under the study's title and finding."""
    base = f"P(> {study.baseline}) [95 % CI]" if study.baseline else "P(> baseline)"
    lines = [f"**{study.title}** — published: {study.published_finding}.", "",
             f"| arm | engine | seeds | env steps / run | score IQM [95 % CI] | mean ± std | "
             f"{base} | final policy, 50 episodes (mean) | prior alone (mean) | published |",
             "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
    paired = [r for r in rows if "paired_diff" in r]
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
    if paired:
        lines += ["", f"Paired on seeds against {study.baseline} (the arms of a seed share their "
                  f"evaluation episodes, training resets and the residual's initialisation, and "
                  f"their prior where it is configured alike; the last column is what the "
                  f"records show); MDD: the smallest true "
                  f"difference a paired t-test finds with 80 % power at α = 0.05 on these "
                  f"seeds, from their spread (Colas et al. 2018):", "",
                  "| arm | paired seeds | Δ score [95 % CI] | sd of Δ | MDD, 80 % power | "
                  "published Δ | seeds the published Δ needs | shared with the baseline, "
                  "from the records |",
                  "|---|---:|---:|---:|---:|---:|---:|---|"]
        for r in paired:
            gap = "—" if r["published_gap"] is None else f"{100 * r['published_gap']:+.1f} pts"
            need = r["seeds_for_published_gap"]
            need = "—" if r["published_gap"] is None else "no gap" if r["published_gap"] == 0 \
                else f"{need}" if need else f"> {power.MAX_SEEDS}"
            lines.append(f"| {r['arm']} | {len(r['paired_seeds'])} | {r['paired_diff']:+.2f} "
                         f"[{r['paired_ci_low']:+.2f}, {r['paired_ci_high']:+.2f}] | "
                         f"{_f(r['paired_sd'])} | {_f(r['mdd_80'])} | {gap} | {need} | "
                         f"{_pairing_text(r.get('pairing_check'))} |")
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
        lists = ("per_seed", "seeds", "train_curve", "paired_seeds", "pairing",
                 "pairing_check")                                      # in the JSON only
        names = list(dict.fromkeys(k for r in rows for k in r if k not in lists))
        w = csv.DictWriter(buf, fieldnames=names, restval="")
        w.writeheader()
        for r in rows:
            w.writerow({k: v for k, v in r.items() if k not in lists})
    with atomic_write(root / f"table-{backend}.csv", newline="") as f:
        f.write(buf.getvalue())
    if rows:
        plot_study(study, rows, root / f"{study.name}-{backend}.png")
    return root, md
