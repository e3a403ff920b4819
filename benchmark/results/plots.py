"""Learning-curve plots from result records (matplotlib, Agg backend: no display needed).

``curve_summary`` does the maths (pure: records in, numbers out); ``plot_curves`` draws them.
One panel per (task, engine), one line per method, each method in the same colour in every
panel (one legend for the figure): the IQM across seeds at each curve point, with its
stratified-bootstrap 95 % CI as a light band. A fixed method (e.g. ``promp``) is drawn as a
dashed horizontal line at the IQM of its score. Points below a learner's budget are evaluated on
the protocol's curve subset; its last point is the score on the whole evaluation set.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Iterable

import numpy as np
from resbench.core.atomic import atomic_write

from resbench.results import stats
from resbench.results.tables import group_records

__all__ = ["Curve", "curve_summary", "plot_curves"]


@dataclass(frozen=True)
class Curve:
    """IQM learning curve of one (task, method, backend) across seeds."""

    task: str
    method: str
    backend: str
    x: np.ndarray
    """Training episodes of the points, increasing; empty for a method without a curve."""
    iqm: np.ndarray
    """IQM across seeds at each point (one value for a method without a curve)."""
    ci_low: np.ndarray
    """Lower end of the bootstrap percentile CI at each point."""
    ci_high: np.ndarray
    """Upper end of that CI."""
    n_seeds: np.ndarray
    """Seeds that have a value at each point."""

    @property
    def flat(self) -> bool:
        """True for a non-learning method: one value for all training budgets."""
        return self.x.size == 0


def _curve_scores(recs: list[dict], x: int) -> list[float]:
    """Per-seed success rate at curve point ``x`` (seeds whose curve has that point)."""
    out = []
    for r in recs:
        pts = [c["success_rate"] for c in r["curve"] if c["train_episodes"] == x]
        if len(pts) > 1:
            raise ValueError(f"{r['cell']['key_hash']} seed {r['cell']['seed']}: the curve lists "
                             f"train_episodes={x} twice")
        out.extend(pts)
    return out


def curve_summary(records: Iterable[dict], rng_seed: int = 0, reps: int = 2000,
                  confidence: float = 0.95) -> list[Curve]:
    """IQM and CI of the success rate across seeds at every curve point of each configuration.

    Points are the union of the seeds' ``train_episodes``; each point uses the seeds that have
    it (points below the budget are on the protocol's curve subset, the last one on the whole
    evaluation set). A fixed method (``spec.method.learns`` false) gives one flat value: its
    score.
    """
    out = []
    for (task, method, backend, budget), recs in sorted(group_records(records).items()):
        flat = not recs[0]["spec"]["method"]["learns"]
        xs = [None] if flat else sorted({c["train_episodes"] for r in recs for c in r["curve"]})
        vals = []
        for x in xs:
            s = [r["success_rate"] for r in recs] if flat else _curve_scores(recs, x)
            a = np.array(s)[:, None]
            rng = np.random.default_rng(stats.derive_seed(rng_seed, "curve", task, method,
                                                          backend, budget, x))
            lo, hi = stats.stratified_bootstrap_ci(a, stats.iqm, rng, reps=reps,
                                                   confidence=confidence)
            vals.append((stats.iqm(a), lo, hi, len(s)))
        v = np.array(vals, dtype=float)
        out.append(Curve(task, method, backend,
                         x=np.array([] if flat else xs, dtype=float),
                         iqm=v[:, 0], ci_low=v[:, 1], ci_high=v[:, 2],
                         n_seeds=v[:, 3].astype(int)))
    return out


def plot_curves(records: Iterable[dict], path: Path | str, rng_seed: int = 0, reps: int = 2000,
                confidence: float = 0.95) -> Path:
    """Plot the success rate vs training episodes to a PNG at ``path``; return the path.

    Raises ``ValueError`` when ``records`` is empty (there would be nothing to draw).
    """
    records = list(records)
    if not records:
        raise ValueError("no records to plot: check the results directory (load_cells reports "
                         "the files it skipped)")
    curves = curve_summary(records, rng_seed=rng_seed, reps=reps, confidence=confidence)

    # A bare Figure (no pyplot) renders through the Agg canvas: no display, no global state.
    from matplotlib.figure import Figure

    panels = sorted({(c.task, c.backend) for c in curves})
    methods = sorted({c.method for c in curves})
    colors = {m: f"C{i % 10}" for i, m in enumerate(methods)}   # one colour per method, everywhere
    fig = Figure(figsize=(max(6.4, 4.6 * len(panels)), 4.0), layout="constrained")
    axes = np.atleast_1d(fig.subplots(1, len(panels), squeeze=False, sharey=True)[0])
    for ax, (task, backend) in zip(axes, panels):
        mine = [c for c in curves if c.task == task and c.backend == backend]
        xmax = max([c.x.max() for c in mine if not c.flat] or [1.0])
        for c in mine:
            color = colors[c.method]
            if c.flat:
                ax.axhline(c.iqm[0], color=color, ls="--", lw=1.5, label=c.method)
                ax.axhspan(c.ci_low[0], c.ci_high[0], color=color, alpha=0.08, lw=0)
            else:
                ax.plot(c.x, c.iqm, color=color, marker="o", ms=3, lw=1.8, label=c.method)
                ax.fill_between(c.x, c.ci_low, c.ci_high, color=color, alpha=0.12, lw=0)
        ax.set_xlim(0, xmax)
        ax.set_title(f"{task} — {backend}")
        ax.set_xlabel("training episodes")
        ax.set_ylim(-0.02, 1.02)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel(f"success rate (IQM, {100 * confidence:.0f}% CI band)")
    handles = {}
    for ax in axes:
        for h, lab in zip(*ax.get_legend_handles_labels()):
            handles.setdefault(lab, h)
    # As many columns as the labels fit across the figure (≈ 0.07 in a character at "small",
    # 0.6 in for the marker and the gap): long labels (a method with overrides) get one column.
    width = fig.get_size_inches()[0]
    fit = int(width // (0.6 + 0.07 * max(map(len, handles), default=1)))
    fig.legend(list(handles.values()), list(handles.keys()), loc="outside lower center",
               ncol=max(1, min(len(handles), 2 * len(panels), fit)), fontsize="small",
               frameon=False)
    path = Path(path)
    with atomic_write(path, "wb") as f:  # readers see the old plot or the new one, never half
        fig.savefig(f, format="png", dpi=120)
    return path
