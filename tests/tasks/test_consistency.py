"""Consistency subsets (study 5): similarity, resampling, the pool, the t-SNE / k-means subsets,
and the ``bc`` method's selection of them from a dataset file."""

from __future__ import annotations

import numpy as np
import pytest

from resbench.baselines.priors.bc_method import BcMethod, BcMethodConfig
from resbench.tasks.demos.consistency import (PoolMap, centred_similarity, pool_ids, resample,
                                              similarity)
from resbench.tasks.demos.dataset import DatasetWriter, EpisodeData, load_dataset

ENV_INFO = {"task_id": "toy-v1", "backend": "pybullet", "max_episode_steps": 40}
COLLECTOR = {"teacher": "scripted", "noise": 0.0}


def test_similarity_is_the_mean_pairwise_cosine():
    x = np.array([[1.0, 0.0], [0.0, 2.0], [3.0, 3.0]])
    c = 1 / np.sqrt(2)
    assert similarity(x) == pytest.approx((0.0 + c + c) / 3)
    assert similarity(np.array([[1.0, 2.0], [2.0, 4.0]])) == pytest.approx(1.0)
    # centred on the mean: two mirror images of the mean point opposite ways
    assert centred_similarity(np.array([[1.0, 1.0], [3.0, 3.0]]), [2.0, 2.0]) == \
        pytest.approx(-1.0)
    with pytest.raises(ValueError, match="at least two"):
        similarity(x[:1])
    with pytest.raises(ValueError, match="zero norm"):
        similarity(np.array([[0.0, 0.0], [1.0, 0.0]]))


def test_resample_interpolates_in_normalized_time():
    traj = np.array([[0.0, 10.0], [1.0, 10.0], [4.0, 10.0]])     # t = 0, 0.5, 1
    r = resample(traj, 5)                                          # t = 0, .25, .5, .75, 1
    np.testing.assert_allclose(r[:, 0], [0.0, 0.5, 1.0, 2.5, 4.0])
    np.testing.assert_allclose(r[:, 1], 10.0)
    np.testing.assert_allclose(resample(traj[:1], 3), np.repeat(traj[:1], 3, axis=0))


def test_the_pool_is_the_first_successful_episodes():
    eps = [{"episode_id": i, "success": i % 3 != 0} for i in range(10)]
    assert pool_ids(eps, 4) == [1, 2, 4, 5]
    with pytest.raises(ValueError, match="a pool of 7 .* has 6"):
        pool_ids(eps, 7)


def _groups(seed: int = 0):
    """Three well-separated groups of 15 trajectories (T = 30, 2-D): A tight with return 1,
    B loose with return 5, C medium spread with return 3."""
    g = np.random.default_rng(seed)
    t = np.linspace(0, 1, 30)[:, None]
    shapes = {"A": (np.hstack([t, t]), 0.005, 1.0), "B": (np.hstack([t, -t]) + 3, 0.08, 5.0),
              "C": (np.hstack([-t, t]) - 3, 0.03, 3.0)}
    acts, rets, group = [], [], []
    for name, (base, spread, ret) in shapes.items():
        for _ in range(15):
            acts.append(base + g.normal(0, spread, base.shape))
            rets.append(ret + g.normal(0, 0.1))
            group.append(name)
    return acts, np.array(rets), np.array(group)


@pytest.mark.filterwarnings("ignore:Number of distinct clusters")   # k = 40 on 45 points
def test_consistency_picks_the_tightest_cluster_and_reward_the_best_clusters():
    acts, rets, group = _groups()
    pm = PoolMap.build(range(45), acts, rets)
    ids = pm.select("consistency", 10, k=3)
    assert len(ids) == 10 and set(group[ids]) == {"A"}
    ids = pm.select("consistency-reward", 20, k=3)
    assert list(group[ids]).count("B") == 15 and list(group[ids]).count("C") == 5
    c_ids = [i for i in ids if group[i] == "C"]        # the 5 of highest return in C
    c_all = np.flatnonzero(group == "C")
    assert sorted(c_ids) == sorted(c_all[np.argsort(-rets[c_all])][:5].tolist())
    d = pm.describe(pm.select("consistency", 10, k=3))
    assert d["n"] == 10 and d["mean_return"] == pytest.approx(1.0, abs=0.1)
    assert d["similarity"] > pm.describe(list(range(45)))["similarity"]
    assert pm.select("consistency", 10, k=3) == pm.select("consistency", 10, k=3)
    with pytest.raises(ValueError, match="no cluster of the 40 has 10"):
        pm.select("consistency", 10, k=40)
    with pytest.raises(ValueError, match="unknown consistency subset"):
        pm.select("consist", 10, k=3)


def _toy_dataset(path):
    acts, rets, _ = _groups()
    with DatasetWriter(path, ENV_INFO, COLLECTOR) as w:
        for i, (a, r) in enumerate(zip(acts, rets)):
            T = len(a)
            rew = np.zeros(T)
            rew[-1] = r
            trunc = np.zeros(T, bool)
            trunc[-1] = True
            w.append(EpisodeData(obs=np.zeros((T + 1, 3)), actions=a, teacher_actions=a,
                                 rewards=rew, terminated=np.zeros(T, bool), truncated=trunc,
                                 wrist=np.zeros((T + 1, 3)), seed=i, success=i != 3,
                                 strategy="s", noise=0.0))
    return load_dataset(path)


def test_bc_selects_consistency_and_pooled_subsets_from_a_dataset(tmp_path):
    ds = _toy_dataset(tmp_path / "toy.h5")
    rng = np.random.default_rng(0)
    method = BcMethod(BcMethodConfig(subset="consistency", subset_n=10, pool=44, clusters=3))
    ids, stats = method._select(ds, rng)
    assert len(ids) == 10 and max(ids) < 15 and 3 not in ids     # group A, never the failure
    assert stats["n"] == 10 and stats["similarity"] > 0.99
    # a pool restricts the return-ranked rules too: the pool is episodes 0..45 less 3, so the
    # highest 5 come from group B (ids 15..29)
    ids, stats = BcMethod(BcMethodConfig(subset="highest", subset_n=5, pool=20))._select(ds, rng)
    assert all(15 <= i < 21 for i in ids) and stats["n"] == 5
    ids, stats = BcMethod(BcMethodConfig(subset="highest", subset_n=5))._select(ds, rng)
    assert stats is None and all(15 <= i < 30 for i in ids)


@pytest.mark.parametrize("overrides, message", [
    ({"subset": "consistency", "subset_n": 10}, "set pool"),
    ({"subset": "consistency", "subset_n": 10, "pool": 20, "clusters": 30}, "clusters = 30"),
    ({"subset": "consistency-reward", "subset_n": 30, "pool": 20, "clusters": 5},
     "subset_n = 30 > pool"),
    ({"subset": "highest", "subset_n": 5, "pool": -1}, "pool = -1"),
])
def test_consistency_config_errors(overrides, message):
    with pytest.raises(ValueError, match=message):
        BcMethodConfig(**overrides)
