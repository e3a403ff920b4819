"""The gate-sensitivity study's figure (``benchmark study gate-sensitivity --backend B``): the
distance gate's radius (1 / 2 / 5 / 10 cm) and the variance gate's ε (1 / 3 / 10 mm) swept on
the block-insertion study's seeds and budget.

Why a study, not a ``benchmark bench`` command: each point is a trained policy scored under the
protocol — cells with records, resumable, shared with the block-insertion study where the
threshold is the default (5 cm, 3 mm: the same resolved spec, so the same run; ``run``) —
which is what a study is; ``bench`` measures the suite itself (speed, solver iterations).

The common table (``steps.write_report``: every arm's IQM [95 % CI]) is written as for any
study; this hook adds ``gate-sensitivity-B.png``: success vs threshold, one panel per gate
(IQM with its CI and the seeds), and beside it the fraction of training steps the gate let the
residual act (``extra.gated_fraction`` of the SAC records, mean over seeds), which shows where
the two gates open at the same phase.
"""

from __future__ import annotations

import json
from pathlib import Path

from resbench.core.atomic import atomic_write
from resbench.results.tables import load_cells
from resbench.studies.catalogue import Study
from resbench.studies.records import arm_records
from resbench.studies.report import study_table

GATES = {"gate_radius": ("distance gate", "radius (cm)", 100.0),
         "gate_eps": ("variance gate", "ε on the ProMP's position std (mm)", 1000.0)}
"""Per threshold field: the gate, its axis label and the factor from metres to that unit."""


def threshold_of(arm) -> tuple[str, float]:
    """``(field, value in the axis unit)`` of a gate-sensitivity arm (its one method override);
    ``ValueError`` for an arm that sets none of ``GATES``."""
    for k, (_, _, unit) in GATES.items():
        if k in arm.method_overrides:
            return k, arm.method_overrides[k] * unit
    raise ValueError(f"arm {arm.label!r} sets no gate threshold ({', '.join(GATES)})")


def sensitivity_points(study: Study, backend: str, out: Path | str) -> list[dict]:
    """Per arm with records: gate field, threshold, the table row's IQM and CI, the per-seed
    scores and the mean gated fraction."""
    rows, _ = study_table(study, backend, out)
    by_arm = {r["arm"]: r for r in rows}
    root = Path(out) / study.name
    records, _ = load_cells(root) if root.is_dir() else ([], [])
    pts = []
    for arm in study.arms:
        row = by_arm.get(arm.label)
        if row is None:
            continue
        field, value = threshold_of(arm)
        recs = arm_records(arm, backend, records, study.train_episodes)
        gated = [r["extra"].get("gated_fraction") for r in recs]
        gated = [g for g in gated if g is not None]
        pts.append({"arm": arm.label, "field": field, "threshold": value, "iqm": row["iqm"],
                    "ci_low": row["ci_low"], "ci_high": row["ci_high"],
                    "per_seed": row["per_seed"],
                    "gated_fraction": sum(gated) / len(gated) if gated else None})
    return pts


def plot_sensitivity(points: list[dict], backend: str, path: Path | str) -> Path:
    """Success (IQM, 95 % CI, seeds) vs threshold, one panel per gate (log x), the gated
    fraction on a second axis."""
    from matplotlib.figure import Figure
    fig = Figure(figsize=(9.0, 3.6), layout="constrained")
    axes = fig.subplots(1, len(GATES), squeeze=False)[0]
    for ax, (field, (gate, label, _)) in zip(axes, GATES.items()):
        pts = sorted((p for p in points if p["field"] == field), key=lambda p: p["threshold"])
        if pts:
            x = [p["threshold"] for p in pts]
            ax.errorbar(x, [p["iqm"] for p in pts],
                        yerr=[[p["iqm"] - p["ci_low"] for p in pts],
                              [p["ci_high"] - p["iqm"] for p in pts]],
                        fmt="o-", capsize=3, color="C0", label="success (IQM, 95 % CI)")
            for p in pts:
                ax.scatter([p["threshold"]] * len(p["per_seed"]), p["per_seed"], s=9,
                           color="C0", alpha=0.35)
            g = [(p["threshold"], p["gated_fraction"]) for p in pts
                 if p["gated_fraction"] is not None]
            if g:
                ax2 = ax.twinx()
                ax2.plot(*zip(*g), "s--", color="C1", ms=4, label="gated fraction (training)")
                ax2.set_ylim(-0.03, 1.03)
                ax2.set_ylabel("fraction of steps the residual acts", color="C1",
                               fontsize="small")
            ax.set_xscale("log")
            ax.set_xticks(x, [f"{v:g}" for v in x])
        ax.set_xlabel(label)
        ax.set_ylim(-0.03, 1.03)
        ax.set_ylabel("success")
        ax.set_title(f"{gate} — {backend}", fontsize="medium")
        ax.grid(alpha=0.3)
        ax.legend(fontsize="x-small", loc="lower left")
    path = Path(path)
    with atomic_write(path, "wb") as f:
        fig.savefig(f, format="png", dpi=110)
    return path


def table_hook(study: Study, request) -> tuple[str, str | None]:
    """The common report, then ``gate-sensitivity-B.{png,json}``."""
    from resbench.studies.steps import write_report
    md, closing = write_report(study, request)
    pts = sensitivity_points(study, request.backend, request.out)
    if pts:
        root = Path(request.out) / study.name
        plot_sensitivity(pts, request.backend, root / f"{study.name}-sweep-{request.backend}.png")
        with atomic_write(root / f"sweep-{request.backend}.json") as f:
            json.dump({"study": study.name, "backend": request.backend, "points": pts}, f,
                      indent=1)
    return md, closing
