"""Studies: named groups of sweeps whose records make one scored table and one figure, with the
published numbers beside ours.

``benchmark study NAME --backend B`` runs every arm of study ``NAME`` on engine ``B`` (each arm
a resumable sweep: one (task, method, method overrides) × the study's seeds, on the local pool
or Ray), then writes ``OUT/NAME/table-B.{md,json,csv}`` and ``OUT/NAME/NAME-B.png``. Every study
states its budget (env steps per run, seeds) and the run records its wall time
(``OUT/NAME/timing-B.json``). ``--budget-steps`` / ``--seeds`` run a smaller version (the table
says which budget its records had).

**Score.** A residual-PPO run's score is the study's: the success rate averaged over the **last
three checkpoints** (``Trained.extra["score_last_checkpoints"]``, each on the protocol's curve
subset); the table also gives the final policy's success on the whole 50-episode evaluation set.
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
uncertainty    write-on-paper: residual-ppo vs uncertainty-loss-ppo vs uncertainty-reward-ppo
=============  ==================================================================================

The study's fifth analysis (consistency: t-SNE and k-means subsets) is not built yet.
"""

from __future__ import annotations

import json
import math
import re
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from resbench.results import stats
from resbench.results.tables import load_cells
from resbench.tasks.atomic import atomic_write

DEFAULT_SEEDS = (0, 1, 2)
DEFAULT_BUDGET_STEPS = 200_000


@dataclass(frozen=True)
class Arm:
    """One row of a study: a method with overrides on a task, run for every seed."""

    label: str
    task: str
    method: str
    method_overrides: dict = field(default_factory=dict)
    published: float | None = None
    """The reference study's success rate (fraction) for this arm, where it reports one."""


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

    def arm(self, label: str) -> Arm:
        for a in self.arms:
            if a.label == label:
                return a
        raise KeyError(label)


def slug(label: str) -> str:
    """A directory name for an arm label."""
    return re.sub(r"[^a-z0-9.]+", "-", label.lower()).strip("-")


# ----------------------------------------------------------------------------- the studies
_WOP = "write-on-paper-v1"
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


def arm_sweep(study: Study, arm: Arm, backend: str, seeds: Sequence[int], budget_steps: int,
              episode_steps: Callable[[str], int] = _episode_steps):
    """The sweep of one arm on ``backend``."""
    from resbench.sweeps.spec import SweepSpec

    d = {"tasks": [arm.task], "methods": [arm.method], "backends": [backend],
         "seeds": list(seeds), "train_episodes": math.ceil(budget_steps / episode_steps(arm.task))}
    if arm.method_overrides:
        d["overrides"] = {"method": arm.method_overrides}
    return SweepSpec.from_dict(d)


def run_study(study: Study, backend: str, out: Path | str, executor, *,
              seeds: Sequence[int] | None = None, budget_steps: int | None = None,
              reuse_stale: bool = False, progress=None, cell_fn: str | None = None,
              resolver=None, resolve_task: Callable[[str], str] | None = None,
              episode_steps: Callable[[str], int] = _episode_steps) -> dict:
    """Run every arm's sweep (resumable) into ``out/NAME/<arm>/``; returns the timing, also
    written to ``out/NAME/timing-BACKEND.json``. Cells that fail get failed records (the sweep's
    rule); the table leaves them out and says so."""
    from resbench.sweeps.run import run_sweep

    seeds = tuple(study.seeds if seeds is None else seeds)
    budget = study.budget_steps if budget_steps is None else int(budget_steps)
    root = Path(out) / study.name
    kw = {}
    if cell_fn is not None:
        kw["cell_fn"] = cell_fn
    if resolver is not None:
        kw["resolver"] = resolver
    if resolve_task is None:
        from resbench.tasks.registry import resolve
        resolve_task = lambda t: resolve(t).id  # noqa: E731
    timing = {"study": study.name, "backend": backend, "seeds": list(seeds),
              "budget_steps": budget, "arms": {}}
    t_all = time.perf_counter()
    for arm in study.arms:
        spec = arm_sweep(study, arm, backend, seeds, budget, episode_steps)
        t0 = time.perf_counter()
        res = run_sweep(spec, root / slug(arm.label), executor, resolve_task=resolve_task,
                        progress=progress, reuse_stale=reuse_stale, checkpoints=True, **kw)
        timing["arms"][arm.label] = {"wall_s": time.perf_counter() - t0, "ran": res.ran,
                                     "skipped": res.skipped, "failed": res.n_failed,
                                     "train_episodes": spec.train_episodes}
    timing["wall_s"] = time.perf_counter() - t_all
    timing["workers"] = getattr(executor, "workers", None)
    root.mkdir(parents=True, exist_ok=True)
    with atomic_write(root / f"timing-{backend}.json") as f:
        json.dump(timing, f, indent=1)
    return timing


# ----------------------------------------------------------------------------- scoring
def _score(rec: dict) -> float:
    s = rec.get("extra", {}).get("score_last_checkpoints")
    return float(rec["success_rate"] if s is None else s)


def study_table(study: Study, backend: str, out: Path | str, rng_seed: int = 0,
                reps: int = 2000, confidence: float = 0.95) -> tuple[list[dict], list[str]]:
    """One row per arm that has records on ``backend``: ``(rows, notes)``; notes name the
    records left out (failed or unreadable) and arms without records."""
    root = Path(out) / study.name
    rows, notes, scores = [], [], {}
    for arm in study.arms:
        d = root / slug(arm.label)
        if not d.is_dir():
            notes.append(f"{arm.label}: no records")
            continue
        recs, skipped = load_cells(d)
        notes += [f"{arm.label}: left out {p}: {why}" for p, why in skipped]
        recs = sorted((r for r in recs if r["cell"]["backend"] == backend),
                      key=lambda r: r["cell"]["seed"])
        if not recs:
            notes.append(f"{arm.label}: no records on {backend}")
            continue
        x = np.array([_score(r) for r in recs])[:, None]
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


def _f(v, nd=2) -> str:
    return "—" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.{nd}f}"


def to_markdown(study: Study, rows: list[dict], notes: list[str]) -> str:
    base = f"P(> {study.baseline}) [95 % CI]" if study.baseline else "P(> baseline)"
    lines = [f"**{study.title}** — published: {study.published_finding}.", "",
             f"| arm | engine | seeds | env steps / run | score IQM [95 % CI] | mean ± std | "
             f"{base} | final policy, 50 episodes (mean) | published |",
             "|---|---|---:|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        poi = "—" if math.isnan(r["poi"]) else \
            f"{r['poi']:.2f} [{r['poi_ci_low']:.2f}, {r['poi_ci_high']:.2f}]"
        pub = "—" if r["published"] is None else f"{100 * r['published']:.1f} %"
        lines.append(f"| {r['arm']} | {r['backend']} | {len(r['seeds'])} | "
                     f"{r['env_steps'] or '—'} | {_f(r['iqm'])} [{_f(r['ci_low'])}, "
                     f"{_f(r['ci_high'])}] | {_f(r['mean'])} ± {_f(r['std'])} | {poi} | "
                     f"{_f(r['final_success_mean'])} | {pub} |")
    lines += [""] + [f"- {n}" for n in notes]
    return "\n".join(lines).rstrip() + "\n"


def plot_study(study: Study, rows: list[dict], path: Path | str) -> Path:
    """Points with CI bars per arm (IQM of the study's score), the published value as a
    cross where the study reports one."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(max(4.0, 1.1 * len(rows) + 1.5), 3.8), layout="constrained")
    ax = fig.subplots()
    xs = np.arange(len(rows))
    for i, r in enumerate(rows):
        ax.errorbar(i, r["iqm"], yerr=[[r["iqm"] - r["ci_low"]], [r["ci_high"] - r["iqm"]]],
                    fmt="o", color="C0", capsize=4, label="ResBench (IQM, 95 % CI)"
                    if i == 0 else None)
        ax.scatter(np.full(len(r["per_seed"]), i + 0.12), r["per_seed"], s=10, color="C0",
                   alpha=0.4, label="seeds" if i == 0 else None)
        if r["published"] is not None:
            ax.scatter(i, r["published"], marker="x", s=60, color="C3",
                       label="published" if not any(q["published"] is not None
                                                    for q in rows[:i]) else None)
    ax.set_xticks(xs, [r["arm"] for r in rows], rotation=20, ha="right", fontsize="small")
    ax.set_ylim(-0.02, 1.02)
    ax.set_ylabel("success (last 3 checkpoints)")
    backend = rows[0]["backend"] if rows else ""
    ax.set_title(f"{study.name} — {backend}", fontsize="medium")
    ax.grid(alpha=0.3, axis="y")
    ax.legend(fontsize="x-small", loc="best")
    path = Path(path)
    with atomic_write(path, "wb") as f:
        fig.savefig(f, format="png", dpi=120)
    return path


def write_outputs(study: Study, backend: str, out: Path | str) -> tuple[Path, str]:
    """Table (md, json, csv) and figure of ``study`` on ``backend`` under ``out/NAME``."""
    import csv
    import io

    rows, notes = study_table(study, backend, out)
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
        w = csv.DictWriter(buf, fieldnames=[k for k in rows[0] if k not in ("per_seed", "seeds")])
        w.writeheader()
        for r in rows:
            w.writerow({k: v for k, v in r.items() if k not in ("per_seed", "seeds")})
    with atomic_write(root / f"table-{backend}.csv", newline="") as f:
        f.write(buf.getvalue())
    if rows:
        plot_study(study, rows, root / f"{study.name}-{backend}.png")
    return root, md
