"""The consistency study's analysis (study 5): the t-SNE map of its pool of successful
episodes, each arm's subset drawn on it, and per subset its mean return and similarity beside the
published similarity (``resbench.tasks.demos.consistency`` makes the map and the subsets).
Registered as the consistency study's analysis hook (``analysis_hook``).
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from resbench.core.atomic import atomic_write
from resbench.datasets import teacher_dataset_for
from resbench.results.tables import _f
from resbench.studies.catalogue import Arm, Study
from resbench.studies.steps import StudyRequest
from resbench.tasks.demos.consistency import pool_map
from resbench.tasks.env import make_task


def analysis_hook(study: Study, request: StudyRequest) -> str:
    """The study's analysis on ``request.backend`` (``consistency_analysis``; the collection
    it needs made first, said every 100 episodes), as markdown."""
    def collecting(i: int, n: int, msg: str = "") -> None:
        if i % 100 == 0 or i == n:
            request.say(f"{study.name}: collection {i}/{n} {msg}")
    return consistency_markdown(consistency_analysis(study, request.backend, request.out,
                                                     progress=collecting))


def _prior_config(arm: Arm):
    """The BC prior's config of a consistency arm (DART's defaults and the arm's ``prior``)."""
    from resbench.baselines.priors.bc_method import DART_PRIOR, BcMethodConfig  # torch
    return BcMethodConfig(**{**DART_PRIOR, **arm.method_overrides.get("prior", {})})


def consistency_analysis(study: Study, backend: str, out: Path | str,
                         dataset_path: Path | str | None = None, progress=None) -> dict:
    """Study 5's analysis (``study``: the catalogue's ``consistency``) on ``backend``: the t-SNE
    map of the pool (the first 500 successful episodes of the study's 2,500-episode collection,
    collected first if it is not cached), coloured by return, with each arm's subset drawn by
    the ``bc`` method's own selection (``BcMethod._select``, so the figure shows what the
    priors train on), and per subset its mean return, similarity and centred similarity beside
    the published similarity. Writes ``out/NAME/analysis-B.json`` and
    ``consistency-tsne-B.png``; returns the JSON."""
    from resbench.baselines.priors.bc_method import BcMethod  # torch
    from resbench.tasks.demos.dataset import load_dataset  # h5py

    cfgs = {a.label: _prior_config(a) for a in study.arms}
    first = next(iter(cfgs.values()))
    published = {a.label: a.published.similarity for a in study.arms if a.published is not None}
    t0 = time.perf_counter()
    if dataset_path is None:
        spec, task = make_task(study.arms[0].task)
        dataset_path = teacher_dataset_for(spec, task.config, backend, first.demos, first.noise,
                                           first.dataset_seed, progress=progress)
    ds = load_dataset(dataset_path)
    t_data = time.perf_counter() - t0
    pm = pool_map(ds, first.pool)
    t1 = time.perf_counter()
    emb = pm.embedding
    t_tsne = time.perf_counter() - t1
    subsets = {}
    for label, cfg in cfgs.items():
        ids, st = BcMethod(cfg)._select(ds, np.random.default_rng(0), pm)
        subsets[label] = {"rule": {"subset": cfg.subset, "subset_n": cfg.subset_n,
                                   "clusters": cfg.clusters, "pool": cfg.pool},
                          "episode_ids": ids, **st,
                          "published_similarity": published.get(label)}
    res = {"study": study.name, "backend": backend, "dataset_id": ds.id,
           "dataset_episodes": len(ds), "pool": list(pm.ids),
           "pool_returns": pm.returns.tolist(), "embedding": emb.tolist(),
           "subsets": subsets, "dataset_s": t_data, "tsne_s": t_tsne,
           "metric": "mean pairwise cosine similarity of the executed action trajectories "
                     "resampled to 50 points (resbench.tasks.demos.consistency.similarity); "
                     "centred: after subtracting the pool's mean trajectory"}
    root = Path(out) / study.name
    root.mkdir(parents=True, exist_ok=True)
    with atomic_write(root / f"analysis-{backend}.json") as f:
        json.dump(res, f, indent=1)
    plot_consistency(res, root / f"consistency-tsne-{backend}.png")
    return res


def consistency_markdown(res: dict) -> str:
    """The subsets of ``consistency_analysis``'s result as a markdown table."""
    lines = [f"**Consistency subsets** ({res['backend']}, pool of {len(res['pool'])} successful "
             f"episodes of dataset {res['dataset_id']}; t-SNE {res['tsne_s']:.0f} s)", "",
             "| subset | rule | n | mean return | similarity | centred similarity | "
             "published similarity |", "|---|---|---:|---:|---:|---:|---:|"]
    for label, s in res["subsets"].items():
        r = s["rule"]
        rule = f"{r['subset']}" + (f", k = {r['clusters']}" if r["subset"].startswith(
            "consistency") else "")
        pub = "—" if s["published_similarity"] is None else f"{s['published_similarity']:.4f}"
        lines.append(f"| {label} | {rule} | {s['n']} | {s['mean_return']:.2f} | "
                     f"{_f(s['similarity'], 4)} | {_f(s['centred_similarity'], 4)} | {pub} |")
    return "\n".join(lines) + "\n"


def plot_consistency(res: dict, path: Path | str) -> Path:
    """The pool's t-SNE map coloured by return, each subset's members outlined."""
    from matplotlib.figure import Figure

    emb = np.asarray(res["embedding"])
    ret = np.asarray(res["pool_returns"])
    where = {e: i for i, e in enumerate(res["pool"])}
    fig = Figure(figsize=(6.4, 5.0), layout="constrained")
    ax = fig.subplots()
    sc = ax.scatter(emb[:, 0], emb[:, 1], c=ret, s=12, cmap="viridis", alpha=0.85)
    fig.colorbar(sc, ax=ax, label="episode return")
    marks = {"consistency 10": ("o", "C3", 90), "reward 10": ("s", "C1", 70),
             "consistency (reward) 50": ("D", "C0", 40)}
    for label, (m, col, size) in marks.items():
        s = res["subsets"].get(label)
        if not s:
            continue
        rows = [where[i] for i in s["episode_ids"]]
        ax.scatter(emb[rows, 0], emb[rows, 1], s=size, marker=m, facecolors="none",
                   edgecolors=col, linewidths=1.2, label=f"{label} (return "
                                                         f"{s['mean_return']:.1f})")
    ax.set_title(f"t-SNE of {len(ret)} successful trajectories — {res['backend']}",
                 fontsize="medium")
    ax.set_xticks([])
    ax.set_yticks([])
    ax.legend(fontsize="x-small", loc="best")
    path = Path(path)
    with atomic_write(path, "wb") as f:
        fig.savefig(f, format="png", dpi=120)
    return path
