"""Consistency of demonstrations: a t-SNE map of successful trajectories, k-means clusters in it,
and the subsets of the uncertainty-aware residual RL study's fifth analysis.

The reference study embeds 500 successful trajectories with t-SNE, clusters the embedding with
k-means (k = 40 and k = 200) and trains priors on subsets that are *consistent* (trajectories
of one cluster, alike) rather than only of high return. It names the subsets and reports a
similarity per subset, but not the exact rules or the metric; ResBench fixes them as follows
(deterministic: every seed of a study gets the same subsets, as with ``highest``):

- **pool**: the first ``pool`` successful episodes of the dataset, by episode id
  (``pool_ids``); every subset below is drawn from it.
- **trajectory features** (``trajectory_features``): an episode's executed actions, resampled
  linearly in normalized time to ``POINTS`` = 50 points and flattened (``(50 · act_dim,)``), so
  episodes of different lengths compare point by point along the motion.
- **embedding** (``embed``): scikit-learn's Barnes–Hut t-SNE (2-D,
  perplexity 30, PCA initialisation, ``random_state`` 0) of the features, each column z-scored
  over the pool first (so no action dimension dominates by its units).
- **clusters** (``cluster``): k-means (``n_init`` 10, ``random_state`` 0) in the t-SNE plane.
- ``"consistency"``, n: among the clusters with at least n members, the one whose members are
  most alike (highest ``similarity``); its n members nearest the cluster's centre (t-SNE plane).
- ``"consistency-reward"``, n: clusters ranked by their members' mean return (high first); the
  members of the best clusters, each cluster's by return (high first), until n are taken.
- **similarity** (``similarity``): the mean pairwise cosine similarity of the subset's
  trajectory features (raw, not z-scored: a value near 1 means the trajectories point the same
  way in action space, as the study's 0.91–0.96), and ``centred_similarity``, the same after
  subtracting the pool's mean trajectory (near 0 for unrelated trajectories: the contrast the
  raw value compresses).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Sequence

import numpy as np

POINTS = 50
"""Time points each trajectory is resampled to (``trajectory_features``)."""
CONSISTENCY_SELECTIONS = ("consistency", "consistency-reward")
"""The subset rules of ``consistency_subset`` (module docstring)."""


def pool_ids(episodes: Sequence[dict], pool: int) -> list[int]:
    """The first ``pool`` successful episode ids, ascending; ``ValueError`` if fewer qualify."""
    ok = sorted(e["episode_id"] for e in episodes if e["success"])
    if pool < 1:
        raise ValueError(f"pool = {pool!r} must be >= 1")
    if len(ok) < pool:
        raise ValueError(f"a pool of {pool} successful episodes was asked for, the dataset has "
                         f"{len(ok)}; collect more episodes or ask for a smaller pool")
    return ok[:pool]


def resample(traj: np.ndarray, points: int = POINTS) -> np.ndarray:
    """``traj`` (T, d) linearly interpolated at ``points`` evenly spaced times of [0, 1]
    (row t of ``traj`` at time t / (T − 1)); a single row is repeated."""
    traj = np.asarray(traj, np.float64)
    if traj.ndim != 2 or len(traj) == 0:
        raise ValueError(f"a trajectory must be a (T, d) array with T >= 1, got {traj.shape}")
    if len(traj) == 1:
        return np.repeat(traj, points, axis=0)
    src = np.linspace(0.0, 1.0, len(traj))
    dst = np.linspace(0.0, 1.0, points)
    return np.stack([np.interp(dst, src, traj[:, j]) for j in range(traj.shape[1])], axis=1)


def trajectory_features(actions: Sequence[np.ndarray], points: int = POINTS) -> np.ndarray:
    """(n, points · d): each episode's actions resampled (``resample``) and flattened."""
    return np.stack([resample(a, points).ravel() for a in actions])


def similarity(features: np.ndarray) -> float:
    """Mean pairwise cosine similarity of the rows of ``features`` (at least two rows)."""
    x = np.asarray(features, np.float64)
    if x.ndim != 2 or len(x) < 2:
        raise ValueError(f"similarity needs at least two trajectories, got {x.shape}")
    norms = np.linalg.norm(x, axis=1)
    if np.any(norms == 0):
        raise ValueError("a trajectory of zero norm has no direction (cosine undefined)")
    u = x / norms[:, None]
    g = u @ u.T
    n = len(x)
    return float((g.sum() - np.trace(g)) / (n * (n - 1)))


def centred_similarity(features: np.ndarray, pool_mean: np.ndarray) -> float:
    """``similarity`` of the rows after subtracting the pool's mean trajectory."""
    return similarity(np.asarray(features, np.float64) - np.asarray(pool_mean, np.float64))


def embed(features: np.ndarray, seed: int = 0, perplexity: float = 30.0) -> np.ndarray:
    """(n, 2): t-SNE of the z-scored ``features`` (module docstring)."""
    from sklearn.manifold import TSNE

    x = np.asarray(features, np.float64)
    std = x.std(axis=0)
    z = (x - x.mean(axis=0)) / np.where(std > 0, std, 1.0)
    perplexity = min(perplexity, (len(x) - 1) / 3.0)
    return TSNE(n_components=2, perplexity=perplexity, init="pca", random_state=seed,
                max_iter=1000).fit_transform(z)


def cluster(embedding: np.ndarray, k: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """k-means of the t-SNE points: ``(labels (n,), centres (k, 2))``."""
    from sklearn.cluster import KMeans

    if not 1 <= k <= len(embedding):
        raise ValueError(f"k = {k} clusters for {len(embedding)} trajectories; need "
                         f"1 <= k <= {len(embedding)}")
    km = KMeans(n_clusters=k, n_init=10, random_state=seed).fit(embedding)
    return km.labels_.astype(np.int64), km.cluster_centers_


@dataclass(frozen=True, eq=False)
class PoolMap:
    """A pool's trajectory features, returns and t-SNE points (row i is episode ``ids[i]``)."""

    ids: tuple[int, ...]
    returns: np.ndarray
    features: np.ndarray
    seed: int = 0
    """``random_state`` of the t-SNE and the k-means."""

    @classmethod
    def build(cls, ids: Sequence[int], actions: Sequence[np.ndarray],
              returns: Sequence[float], seed: int = 0) -> PoolMap:
        return cls(tuple(int(i) for i in ids), np.asarray(returns, np.float64),
                   trajectory_features(actions), seed)

    @functools.cached_property
    def embedding(self) -> np.ndarray:
        """(n, 2) t-SNE points (``embed``), computed on first use."""
        return embed(self.features, seed=self.seed)

    def rows(self, ids: Sequence[int]) -> np.ndarray:
        where = {e: r for r, e in enumerate(self.ids)}
        return np.array([where[int(i)] for i in ids], np.int64)

    def select(self, how: str, n: int, k: int) -> list[int]:
        """Episode ids of the ``how`` subset of n (module docstring), ascending."""
        if how not in CONSISTENCY_SELECTIONS:
            raise ValueError(f"unknown consistency subset {how!r}; valid: "
                             f"{', '.join(CONSISTENCY_SELECTIONS)}")
        if not 1 <= n <= len(self.ids):
            raise ValueError(f"a {how} subset of {n} from a pool of {len(self.ids)}")
        labels, centres = cluster(self.embedding, k, self.seed)
        if how == "consistency":
            best, best_sim = None, -np.inf
            for c in range(k):
                rows = np.flatnonzero(labels == c)
                if len(rows) < max(n, 2):
                    continue
                s = similarity(self.features[rows])
                if s > best_sim:
                    best, best_sim = rows, s
            if best is None:
                sizes = np.bincount(labels, minlength=k)
                raise ValueError(f"no cluster of the {k} has {n} members (largest "
                                 f"{sizes.max()}); use fewer clusters or a smaller n")
            d = np.linalg.norm(self.embedding[best] - centres[labels[best[0]]], axis=1)
            chosen = best[np.lexsort((np.array(self.ids)[best], d))[:n]]
        else:
            order = sorted(range(k), key=lambda c: (-self.returns[labels == c].mean(), c))
            chosen = []
            for c in order:
                rows = np.flatnonzero(labels == c)
                rows = rows[np.lexsort((np.array(self.ids)[rows], -self.returns[rows]))]
                chosen.extend(rows[:n - len(chosen)].tolist())
                if len(chosen) == n:
                    break
            chosen = np.array(chosen, np.int64)
        return sorted(self.ids[r] for r in chosen)

    def describe(self, ids: Sequence[int]) -> dict:
        """Mean return, similarity and centred similarity of the subset ``ids``."""
        rows = self.rows(ids)
        mean = self.features.mean(axis=0)
        return {"n": len(rows), "mean_return": float(self.returns[rows].mean()),
                "similarity": similarity(self.features[rows]) if len(rows) > 1 else None,
                "centred_similarity": centred_similarity(self.features[rows], mean)
                if len(rows) > 1 else None}


def pool_map(dataset, pool: int, seed: int = 0) -> PoolMap:
    """The ``PoolMap`` of the first ``pool`` successful episodes of ``dataset``
    (a ``resbench.tasks.demos.dataset.Dataset``)."""
    ids = pool_ids(dataset.episodes, pool)
    actions = dataset.episode_actions(ids)
    returns = [dataset.episodes[i]["return"] for i in ids]
    return PoolMap.build(ids, actions, returns, seed=seed)
