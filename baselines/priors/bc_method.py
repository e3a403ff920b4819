"""The ``bc`` method: a behaviour-cloning policy trained on the task's teacher demonstrations.

BC learns from demonstrations, not from env episodes, so its cells have a budget of 0 training
episodes (``learns=False``); the runner scores its final policy on the protocol's evaluation
set like every other method's.

``train``:

1. the dataset: ``ctx.teacher_dataset(demos, noise)`` — ``demos`` episodes of the task's
   scripted teacher at action-noise std ``noise``, reset from the protocol's training seeds of
   the cell's root seed and cached (``resbench.datasets.teacher_dataset_for``) — or the HDF5
   file ``dataset``;
2. the subset: ``select_episodes(dataset, subset, subset_n or None, rng)``, or with a
   ``pool`` the same rule on the pool's episodes, or a consistency subset of the pool's t-SNE
   map (``resbench.tasks.demos.consistency``);
3. the fit: ``train_bc`` on the subset's (o_t, a_t) pairs, split by episode (``bc``'s config),
   the action output clipped to the env's action space where it is finite;
4. the policy: ``work_dir/policy.safetensors`` + ``policy.json`` (``save_bc``, ``policy_class``
   ``"bc"``, plus the seed, the method config and the episode length), which ``benchmark eval
   --policy`` loads with ``load_policy``.

Randomness: two generators spawned from ``SeedSequence([ctx.seed, 3])`` — one draws the subset
(``random``), one is ``train_bc``'s rng (split, weights, minibatches) — so a cell's seed fixes
the policy bit for bit (on the CPU, one thread).
"""

from __future__ import annotations

import dataclasses
import json
import math
import tempfile
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Literal

import numpy as np

from resbench.baselines.base import Method, RunContext, Trained, check_episode_steps
from resbench.baselines.priors.bc_checkpoint import (
    POLICY_CLASS, POLICY_JSON, bc_checkpoint_info, load_bc, save_bc)
from resbench.baselines.priors.bc_policy import BcConfig
from resbench.baselines.priors.bc_training import train_bc
from resbench.core.atomic import atomic_write
from resbench.core.config import to_dict
from resbench.tasks.demos.consistency import CONSISTENCY_SELECTIONS, pool_map
from resbench.tasks.demos.dataset import load_dataset
from resbench.tasks.demos.subsets import SELECTIONS, select_episodes

_WHOLE = ("all", "successful")
"""Subset modes that take every qualifying episode (``subset_n`` must be 0)."""
BC_SELECTIONS = SELECTIONS + CONSISTENCY_SELECTIONS
"""The subset rules of the ``bc`` method (``BcMethodConfig.subset``)."""
_RNG_TAG = 3
"""Second word of the method's SeedSequence (``SeedSequence([seed, 3])``)."""


DART_PRIOR = {"noise": 0.005, "labels": "teacher", "subset": "all"}
"""Overrides of ``BcMethodConfig`` that make the ``bc-dart`` method and residual PPO's default
prior: demonstrations executed with 5 mm / 5 mrad noise, labelled with the teacher's noise-free
actions (measured on trigger-lever, SAPIEN, seed 0, 50 episodes: 46 % held-out success, against
0 % for noise-free demonstrations and 12 % for the noisy actions as labels)."""


@dataclass(frozen=True)
class BcMethodConfig:
    """Configuration of the ``bc`` method. Unknown keys are an error."""

    demos: int = 50
    """Teacher episodes collected (``ctx.teacher_dataset(demos, noise)``). Must stay at its
    default when ``dataset`` is given."""
    noise: float = 0.0
    """Std of the teacher's Gaussian action noise, in the action's units (≥ 0). Must stay at
    its default when ``dataset`` is given."""
    subset: Literal["all", "successful", "random", "highest", "middle", "lowest",
                    "consistency", "consistency-reward"] = "successful"
    """Which episodes BC trains on (``resbench.tasks.demos.subsets.select_episodes``): every
    one, every successful one, or ``subset_n`` successful ones drawn at random or of the
    highest / middle / lowest returns; or ``subset_n`` of one k-means cluster of the pool's
    t-SNE map whose trajectories are most alike (``consistency``), or of the clusters of
    highest mean return (``consistency-reward``; both
    ``resbench.tasks.demos.consistency``)."""
    subset_n: int = 0
    """Episodes of the ``random`` / ``highest`` / ``middle`` / ``lowest`` / consistency
    subsets (≥ 1 for them); 0 for ``all`` and ``successful``, which take every qualifying
    episode."""
    pool: int = 0
    """Draw the subset from the first ``pool`` successful episodes (by id) only; 0 = from the
    whole dataset. The consistency subsets need a pool (their t-SNE map is of the pool)."""
    clusters: int = 40
    """k of the k-means of the consistency subsets (the study uses 40 and 200)."""
    bc: BcConfig = field(default_factory=BcConfig)
    """The network and its fit (``resbench.baselines.priors.bc_policy.BcConfig``)."""
    dataset_seed: int = -1
    """Root seed whose training seeds the collected dataset resets from; −1 = the cell's own
    seed. A study that compares subsets of **one** collection across seeds (e.g. 2,500
    episodes, then 50 of the highest return per seed) fixes it, so every seed draws its subset
    from the same episodes and the collection is made once; the subset draw still uses the
    cell's seed. Training seeds never overlap an evaluation set, so it is safe for any root."""
    dataset: str = ""
    """Path of an existing HDF5 teacher dataset to train on instead of collecting one; then
    ``demos`` and ``noise`` describe nothing and setting them is an error. Empty: collect."""
    labels: Literal["executed", "teacher"] = "executed"
    """What BC imitates: the executed (noisy) actions of the dataset — imperfect demonstrations,
    the study's setting — or the teacher's noise-free actions in the same states, which with
    ``noise > 0`` teach the corrections back to the plan (DART, Laskey et al. 2017)."""
    relative: bool = True
    """Fit the action's offset from the task's holding action (``hold_obs_indices`` of the
    env: the observed joint positions the action's targets refer to) instead of the absolute
    target (``resbench.baselines.priors.bc_policy``: absolute joint targets give the copycat
    "stay where you are" prior). An error for a task that defines no holding action."""

    def __post_init__(self) -> None:
        if isinstance(self.demos, bool) or not isinstance(self.demos, int) or self.demos < 1:
            raise ValueError(f"demos = {self.demos!r} must be an integer >= 1")
        if isinstance(self.noise, bool) or not isinstance(self.noise, (int, float)) \
                or not math.isfinite(self.noise) or self.noise < 0:
            raise ValueError(f"noise = {self.noise!r} must be a finite number >= 0")
        if self.subset not in BC_SELECTIONS:
            raise ValueError(f"subset = {self.subset!r} must be one of "
                             f"{', '.join(BC_SELECTIONS)}")
        for name in ("pool", "clusters"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 0:
                raise ValueError(f"{name} = {v!r} must be an integer >= 0")
        if self.subset in CONSISTENCY_SELECTIONS:
            if self.pool < 2:
                raise ValueError(f"subset = {self.subset!r} draws from a t-SNE map of a pool "
                                 f"of successful episodes: set pool (e.g. 500), got "
                                 f"{self.pool}")
            if not 1 <= self.clusters <= self.pool:
                raise ValueError(f"clusters = {self.clusters} must be in 1 .. pool "
                                 f"({self.pool})")
            if self.subset_n > self.pool:
                raise ValueError(f"subset_n = {self.subset_n} > pool = {self.pool}")
        n = self.subset_n
        if isinstance(n, bool) or not isinstance(n, int) or n < 0:
            raise ValueError(f"subset_n = {n!r} must be an integer >= 0")
        if self.subset in _WHOLE and n != 0:
            raise ValueError(f"subset_n = {n} with subset = {self.subset!r}, which takes every "
                             f"qualifying episode; leave subset_n at 0, or use random / "
                             f"highest / middle / lowest for {n} episodes")
        if self.subset not in _WHOLE and n < 1:
            raise ValueError(f"subset = {self.subset!r} needs subset_n >= 1 (how many "
                             f"episodes)")
        if isinstance(self.dataset_seed, bool) or not isinstance(self.dataset_seed, int) \
                or self.dataset_seed < -1:
            raise ValueError(f"dataset_seed = {self.dataset_seed!r} must be an integer >= 0, "
                             f"or -1 for the cell's own seed")
        if not isinstance(self.bc, BcConfig):
            raise ValueError(f"bc must be a BcConfig, got {type(self.bc).__name__}")
        defaults = {f.name: f.default for f in dataclasses.fields(self)}
        if self.dataset and (self.demos, self.noise) != (defaults["demos"], defaults["noise"]):
            raise ValueError(f"dataset = {self.dataset!r} is given, so demos and noise (which "
                             f"describe a dataset to collect) must stay at their defaults; got "
                             f"demos = {self.demos}, noise = {self.noise}")


assert typing.get_args(typing.get_type_hints(BcMethodConfig)["subset"]) == BC_SELECTIONS, \
    "BcMethodConfig.subset must list subsets.SELECTIONS and consistency.CONSISTENCY_SELECTIONS"


def _bounds(space) -> tuple[np.ndarray | None, np.ndarray | None]:
    """The action space's bounds where finite (None for a side that is unbounded)."""
    low, high = np.asarray(space.low, np.float64), np.asarray(space.high, np.float64)
    low = np.where(np.isfinite(low), low, -np.inf)
    high = np.where(np.isfinite(high), high, np.inf)
    return (None if np.isinf(low).all() else low), (None if np.isinf(high).all() else high)


class BcMethod(Method):
    """Behaviour cloning on teacher demonstrations (module docstring)."""

    config_class = BcMethodConfig
    policy_class = POLICY_CLASS

    def _dataset(self, ctx: RunContext):
        c = self.config
        if c.dataset:
            path = Path(c.dataset)
        elif c.dataset_seed >= 0:
            path = Path(ctx.teacher_dataset(c.demos, c.noise, c.dataset_seed))
        else:
            path = Path(ctx.teacher_dataset(c.demos, c.noise))
        return load_dataset(path)

    def _select(self, ds, rng: np.random.Generator, pm=None) -> tuple[list[int], dict | None]:
        """Episode ids of the configured subset, and (with a pool) the subset's mean return and
        trajectory similarity (``PoolMap.describe``); ``pm``: the pool's ``PoolMap`` if the
        caller has it (its t-SNE is then computed once for several subsets)."""
        c = self.config
        if not c.pool:
            return select_episodes(ds, c.subset, c.subset_n or None, rng=rng), None
        if pm is None or len(pm.ids) != c.pool:
            pm = pool_map(ds, c.pool)
        if c.subset in CONSISTENCY_SELECTIONS:
            ids = pm.select(c.subset, c.subset_n, c.clusters)
        else:
            pool = [ds.episodes[i] for i in pm.ids]
            ids = select_episodes(pool, c.subset, c.subset_n or None, rng=rng)
        return ids, pm.describe(ids)

    def train(self, ctx: RunContext) -> Trained:
        c = self.config
        ds = self._dataset(ctx)
        subset_rng, fit_rng = (np.random.default_rng(s) for s in
                               np.random.SeedSequence([ctx.seed, _RNG_TAG]).spawn(2))
        ids, subset_stats = self._select(ds, subset_rng)
        env = ctx.make_env()
        try:
            obs_space, act_space = env.observation_space, env.action_space
            hold = getattr(env.unwrapped, "hold_obs_indices", None) if c.relative else None
        finally:
            env.close()
        if c.relative and hold is None:
            raise ValueError("bc with relative targets needs the task's holding action "
                             "(TaskEnv.hold_obs_indices); this task has none: set "
                             "method.relative=false")
        if (ds.obs_dim, ds.act_dim) != (obs_space.shape[0], act_space.shape[0]):
            raise ValueError(f"{ds.path}: obs/action dims ({ds.obs_dim}, {ds.act_dim}) do not "
                             f"fit the task's ({obs_space.shape[0]}, {act_space.shape[0]}); "
                             f"is it a dataset of another task?")
        obs, actions = ds.transitions(ids, labels=c.labels)
        low, high = _bounds(act_space)
        work = Path(ctx.work_dir) if ctx.work_dir is not None else \
            Path(tempfile.mkdtemp(prefix="resbench-bc-"))
        ctx.progress(0, 1, f"bc: fitting {len(obs)} transitions of {len(ids)} episodes")
        res = train_bc(obs, actions, c.bc, fit_rng,
                       out_dir=work / "epochs" if c.bc.checkpoint_epochs else None,
                       episode_ids=ds.transition_episode_ids(ids), dataset_id=ds.id,
                       action_low=low, action_high=high,
                       hold_index=None if hold is None else np.asarray(hold))
        save_policy(work, res.policy, self, ctx, ds.id,
                    {"train": res.train_episodes, "val": res.val_episodes})
        ctx.progress(1, 1, f"bc: train MSE {res.train_mse[-1]:.3g}")
        episodes = ds.episodes
        extra = {
            # the file by its cache folder and name (no machine path in records); its content
            # is identified by dataset_id
            "dataset_id": ds.id, "dataset_file": f"{ds.path.parent.name}/{ds.path.name}",
            "dataset_episodes": len(ds),
            "teacher_success_rate": sum(e["success"] for e in episodes) / len(episodes),
            "subset": c.subset, "subset_n": c.subset_n, "pool": c.pool, "episode_ids": ids,
            "subset_stats": subset_stats,
            "val_episode_ids": res.val_episodes, "n_transitions": int(len(obs)),
            "final_train_mse": res.train_mse[-1],
            "final_val_mse": res.val_mse[-1] if res.val_mse else None,
        }
        return Trained(policy=res.policy.as_policy(), extra=extra, checkpoint=work,
                       dataset=ds.path)


def save_policy(work_dir: Path, policy, method: BcMethod, ctx: RunContext, dataset_id: str,
                episodes: dict) -> Path:
    """``work_dir/policy.safetensors`` + ``policy.json`` (``save_bc``), the JSON completed with
    the seed, the method config and the episode length (rewritten atomically, still last); the
    runner then adds the run's provenance."""
    save_bc(work_dir, policy, epoch=method.config.bc.epochs, dataset_id=dataset_id,
            episodes=episodes)
    jpath = Path(work_dir) / POLICY_JSON
    meta = json.loads(jpath.read_text())
    meta.update({"seed": ctx.seed, "method_config": to_dict(method.config),
                 "max_episode_steps": ctx.max_episode_steps})
    with atomic_write(jpath) as f:
        json.dump(meta, f, indent=1, sort_keys=True)
        f.write("\n")
    return work_dir


def load_policy(work_dir: Path, demos: Callable[[int, int], np.ndarray],
                max_episode_steps: int) -> tuple[Callable[[np.ndarray, int], np.ndarray], dict]:
    """The BC policy saved in ``work_dir`` and its identity (``POLICY_LOADERS["bc"]``).

    Reads only ``policy.json`` and ``policy.safetensors`` (``load_bc``; ``demos`` is not
    used: the policy needs no demonstrations). Raises ``ValueError`` if a file is missing or
    damaged, or if the policy was trained for another episode length (its observation's phase
    t / T would mean something else).
    """
    policy = load_bc(work_dir)
    meta = bc_checkpoint_info(work_dir)
    check_episode_steps(meta, max_episode_steps, work_dir, missing_ok=True)
    return policy.as_policy(), {"class": POLICY_CLASS, "seed": meta.get("seed"),
                                "config": meta["config"], "dataset_id": meta.get("dataset_id")}
