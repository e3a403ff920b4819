"""Block insertion's final precision, beside the study's success (the block-insertion study's
table hook, ``table_hook``).

What the records already carry: every episode's metrics at its **last** step
(``BlockInsertionTask.evaluate``), with the tip frame at the centre of the held block's bottom
face and the inserted pose p* = (0, 0, −hole_depth) in the target (hole) frame:

- ``pos_error_mm`` = 1000 ‖p − p*‖, the final position error of the block in the hole frame;
- ``lateral_mm`` = 1000 ‖(p_x, p_y)‖, its lateral part (off the hole's axis);
- ``depth_mm`` = −1000 p_z, the depth below the mouth, from which the axial part is
  ``axial_mm`` = 1000 hole_depth − depth_mm (above the hole's bottom; the record's task config
  gives hole_depth), and ‖(lateral, axial)‖ = pos_error.

So no record needs a new field (the fingerprint's digest of ``metrics`` is untouched). The
table gives, per arm, the median and 90th percentile of each over the final episodes of all its
seeds (50 per seed, pooled), over all episodes and over the successful ones, and the fraction of
episodes within 3 mm, beside the seed study's "final insertion precision under 3 mm". Success
itself needs lateral ≤ 3 mm and depth ≥ 90 % of the hole (36 mm): a success can still be up to
4 mm short of the bottom, which the axial part shows.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from resbench.core.atomic import atomic_write
from resbench.results.tables import load_cells
from resbench.studies.catalogue import Study
from resbench.studies.records import arm_records
from resbench.studies.run import episodes_per_run, task_episode_steps

PARTS = ("pos_error_mm", "lateral_mm", "axial_mm")
"""The precision columns: the final position error and its lateral and axial parts."""
SEED_CLAIM_MM = 3.0
"""The seed study's claim: final insertion precision under 3 mm."""


def final_errors(rec: dict) -> dict[str, np.ndarray]:
    """``{part: (episodes,) mm}`` of one block-insertion record (``PARTS``), and ``success``
    (bool). ``ValueError`` if the record's episodes lack the metrics (another task)."""
    try:
        depth = 1e3 * float(rec["spec"]["task"]["config"]["hole_depth"])
        m = [e["metrics"] for e in rec["episodes"]]
        out = {"pos_error_mm": np.array([x["pos_error_mm"] for x in m], dtype=float),
               "lateral_mm": np.array([x["lateral_mm"] for x in m], dtype=float),
               "axial_mm": np.array([depth - x["depth_mm"] for x in m], dtype=float)}
    except KeyError as e:
        raise ValueError(f"{rec['cell']['task']}/{rec['cell']['method']} seed "
                         f"{rec['cell']['seed']}: its episodes carry no {e} (precision is "
                         f"block insertion's: pos_error_mm, lateral_mm, depth_mm)") from None
    out["success"] = np.array([bool(e["success"]) for e in rec["episodes"]])
    return out


def summarise(records: list[dict]) -> dict:
    """Pooled over the records' episodes: per part the median and 90th percentile (mm) over
    all episodes and over the successful ones (None where none succeeded), the fraction of
    episodes whose final position error is under ``SEED_CLAIM_MM``, and the counts."""
    errs = [final_errors(r) for r in records]
    pooled = {k: np.concatenate([e[k] for e in errs]) for k in (*PARTS, "success")}
    ok = pooled["success"]
    out = {"episodes": int(ok.size), "successes": int(ok.sum()),
           "within_3mm": float(np.mean(pooled["pos_error_mm"] < SEED_CLAIM_MM))}
    for k in PARTS:
        x = pooled[k]
        out[k] = {"median": float(np.median(x)), "p90": float(np.quantile(x, 0.9)),
                  "median_success": float(np.median(x[ok])) if ok.any() else None,
                  "p90_success": float(np.quantile(x[ok], 0.9)) if ok.any() else None}
    return out


def precision_rows(study: Study, backend: str, out: Path | str) -> list[dict]:
    """One row per arm of ``study`` with records on ``backend`` (of the study's budget):
    ``{"arm", "seeds", **summarise(...)}``."""
    root = Path(out) / study.name
    if not root.is_dir():
        return []
    records, _ = load_cells(root)
    rows = []
    for arm in study.arms:
        n = episodes_per_run(study, arm.task, None, task_episode_steps) \
            if study.train_episodes is not None else None
        recs = arm_records(arm, backend, records, n)
        if recs:
            rows.append({"arm": arm.label, "backend": backend,
                         "seeds": [r["cell"]["seed"] for r in recs], **summarise(recs)})
    return rows


def _mm(v: float | None) -> str:
    return "—" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.1f}"


def precision_markdown(rows: list[dict]) -> str:
    """The precision table: per arm, median / 90th percentile (mm) of the final position error
    and its lateral and axial parts, over all episodes and over the successful ones."""
    if not rows:
        return ""
    lines = [f"**Final precision** (last step of each held-out episode, all seeds pooled; "
             f"block in the hole frame, mm; median / 90th percentile) — the seed study: "
             f"\"final insertion precision under {SEED_CLAIM_MM:g} mm\".", "",
             "| arm | episodes | successes | position error, all | lateral, all | axial, all "
             f"| position error, successes | lateral, successes | axial, successes "
             f"| position error < {SEED_CLAIM_MM:g} mm |",
             "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        cols = [f"{_mm(r[k]['median'])} / {_mm(r[k]['p90'])}" for k in PARTS]
        cols += [f"{_mm(r[k]['median_success'])} / {_mm(r[k]['p90_success'])}" for k in PARTS]
        lines.append(f"| {r['arm']} | {r['episodes']} | {r['successes']} | "
                     + " | ".join(cols) + f" | {100 * r['within_3mm']:.0f} % |")
    lines += ["", "Axial: height of the block's bottom face above the hole's bottom; success "
              "needs lateral ≤ 3 mm and depth ≥ 90 % of the 40 mm hole (axial ≤ 4 mm)."]
    return "\n".join(lines) + "\n"


def table_hook(study: Study, request) -> tuple[str, str | None]:
    """The common report (``steps.write_report``), then the precision table appended to
    ``table-B.md`` and written to ``precision-B.json``."""
    from resbench.studies.steps import write_report
    md, closing = write_report(study, request)
    rows = precision_rows(study, request.backend, request.out)
    if not rows:
        return md, closing
    extra = precision_markdown(rows)
    md = md.rstrip() + "\n\n" + extra
    root = Path(request.out) / study.name
    with atomic_write(root / f"table-{request.backend}.md") as f:
        f.write(md)
    with atomic_write(root / f"precision-{request.backend}.json") as f:
        json.dump({"study": study.name, "backend": request.backend, "rows": rows}, f, indent=1)
    return md, closing
