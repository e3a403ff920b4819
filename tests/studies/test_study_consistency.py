"""The consistency study's analysis hook (``resbench.studies.analyses.consistency``)."""

from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path

from resbench import studies

sys.path.insert(0, str(Path(__file__).parents[1] / "tasks"))
from test_consistency import _toy_dataset  # noqa: E402


def test_consistency_analysis_draws_each_arm_subset_as_the_prior_would(tmp_path):
    """On a toy dataset of three groups (pool shrunk to 44, k to 3): the figure and JSON are
    written, each subset is the ``bc`` method's own selection, and the consistency subset is
    more alike than the whole pool."""
    ds = _toy_dataset(tmp_path / "toy.h5")
    small = {"consistency (reward) 50": {"subset_n": 20, "clusters": 3},
             "reward 10": {}, "consistency 10": {"clusters": 3}, "all 500": {}}
    base = studies.STUDIES["consistency"]
    arms = tuple(dataclasses.replace(a, method_overrides={"prior": {
        **a.method_overrides["prior"], "pool": 44, **small[a.label]}}) for a in base.arms)
    study = dataclasses.replace(base, arms=arms)
    res = studies.consistency_analysis(study, "pybullet", tmp_path / "out", dataset_path=ds.path)
    root = tmp_path / "out" / "consistency"
    assert json.loads((root / "analysis-pybullet.json").read_text())["subsets"] == \
        json.loads(json.dumps(res["subsets"]))
    assert (root / "consistency-tsne-pybullet.png").stat().st_size > 10_000
    sub = res["subsets"]
    assert [sub[k]["n"] for k in small] == [20, 10, 10, 44]
    assert max(sub["consistency 10"]["episode_ids"]) < 15          # the tight group
    assert sub["consistency 10"]["similarity"] > sub["all 500"]["similarity"]
    assert sub["consistency 10"]["published_similarity"] == 0.9639   # the arm's published
    assert sub["all 500"]["published_similarity"] is None
    assert len(res["embedding"]) == 44
    md = studies.consistency_markdown(res)
    assert "| consistency 10 | consistency, k = 3 | 10 |" in md
