"""What every method gets and gives: the run context in, episode outcomes and a curve out.

Methods see the task only through the gymnasium API (``ctx.make_env()``) and the task's public
demonstration data (``ctx.demos(n, seed)``; ``ctx.teacher_dataset(n, noise)`` for tasks with a
scripted teacher); they never import an engine.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, ClassVar

import gymnasium as gym
import numpy as np

from resbench.tasks.geometry import Pose


def no_teacher_dataset(n: int, noise: float, root_seed: int | None = None) -> Path:
    """``RunContext.teacher_dataset`` of a task without a scripted teacher: always an error."""
    raise ValueError("this task has no scripted teacher (its TaskSpec.teacher_entry_point is "
                     "empty), so there are no teacher datasets; methods that learn from teacher "
                     "demonstrations (e.g. bc) run on the tasks that have one, or take a "
                     "dataset file (bc: method.dataset=PATH)")


Policy = Callable[[np.ndarray, int], np.ndarray]
"""``policy(obs, step) -> action``; ``step`` is the policy step of the episode (0 at reset, when
a stateful policy resets itself)."""


def check_episode_steps(meta: dict, max_episode_steps: int, work_dir: Path | str,
                        missing_ok: bool = False) -> None:
    """A saved policy's loaders' one check of its episode length: ``ValueError`` if the policy
    in ``work_dir``, whose ``policy.json`` is ``meta``, was trained for another number of steps
    per episode than ``max_episode_steps`` (the evaluation task config's ``episode_steps``),
    since its observation's phase t / T would mean something else. With ``missing_ok`` a
    ``meta`` without ``max_episode_steps`` passes (BC's loader)."""
    trained = meta.get("max_episode_steps")
    if trained is None and missing_ok:
        return
    if trained != max_episode_steps:
        raise ValueError(f"the policy in {work_dir} was trained with {trained}-step episodes; "
                         f"the evaluation task has {max_episode_steps}")


@dataclass(frozen=True)
class EpisodeOutcome:
    """The result of one evaluation episode."""

    index: int
    """Position in the evaluation set."""
    seed: int
    """Seed passed to ``env.reset`` (fixes the start state)."""
    success: bool
    """Task success at the episode's last step."""
    ret: float
    """Undiscounted return."""
    length: int
    """Policy steps."""
    metrics: dict = field(default_factory=dict)
    """The task's numeric end-of-episode metrics: its last info's numbers beyond ``success`` and
    ``fail`` (block insertion: ``pos_error_mm``, ``ori_error_deg``, ``depth_mm``,
    ``lateral_mm``)."""

    def to_record(self) -> dict:
        return {"index": self.index, "seed": self.seed, "success": self.success,
                "return": self.ret, "length": self.length, "metrics": dict(self.metrics)}


@dataclass
class Trained:
    """What a method's ``train`` returns to the runner, which then scores ``policy`` on the
    protocol's evaluation set (``resbench.protocol``)."""

    policy: Policy
    """The final policy: deterministic, or drawing from a generator seeded by the episode (an
    episode's outcome depends on its reset seed alone; ``resbench.protocol``)."""
    curve: list[dict] = field(default_factory=list)
    """Curve points below the budget (``ctx.curve_point``); the runner adds the final one."""
    extra: dict = field(default_factory=dict)
    """Method-specific diagnostics (JSON-ready), stored in the record."""
    checkpoint: Path | None = None
    """Where the trained policy was saved (``benchmark eval --policy`` reads it), if it was."""
    dataset: Path | None = None
    """The demonstration file the method trained on, if any: for a method that builds on
    this one (residual PPO reads its prior's data); not recorded (a path on this machine)."""
    eval_workers: int = 0
    """Worker processes the runner scores ``policy`` with (``evaluate_batched``, a stateless
    policy only; 0: in the runner's process with ``evaluate``). The outcomes are the same
    either way; a method that trained on that many worker processes sets it."""


@dataclass
class RunContext:
    """Everything a method may use, built by the runner from the resolved cell."""

    make_env: Callable[[], gym.Env]
    """Builds a fresh env of the cell's task and engine."""
    demos: Callable[[int, int], np.ndarray]
    """``demos(n, seed)`` → (n, T+1, 7) demonstrations of the task (cached)."""
    seed: int
    """The cell's root seed."""
    train_episodes: int
    """Training budget in episodes (0 for fixed methods)."""
    train_seeds: list[int]
    """Reset seeds of the training episodes (the protocol's training stream, ``train_episodes``
    of them; disjoint from every evaluation seed)."""
    curve_budgets: list[int]
    """Training-episode counts at which a learner calls ``curve_point`` (0, K, 2K, ... below
    the budget; the runner scores the budget itself)."""
    curve_seeds: list[int]
    """The protocol's fixed curve subset of the evaluation set."""
    max_episode_steps: int
    """Policy steps per episode of the task."""
    work_dir: Path | None = None
    """Where a method may keep checkpoints to resume from (None: no checkpoints)."""
    teacher_dataset: Callable[..., Path] = no_teacher_dataset
    """``teacher_dataset(n, noise, root_seed=None)`` → path of an HDF5 dataset
    (``resbench.tasks.demos.dataset``) of ``n`` scripted-teacher episodes of the cell's task,
    engine and task config at action-noise std ``noise``, reset from the protocol's training
    seeds of ``root_seed`` (default: the cell's root seed; disjoint from every evaluation set);
    collected on first use, then cached. Raises ``ValueError`` for a task without a teacher."""
    progress: Callable[[int, int, str], None] = lambda done, total, msg: None
    """``progress(done, total, message)`` for the CLI's progress display."""

    def curve_point(self, env: gym.Env, policy: Policy, train_episodes: int,
                    **extra: float) -> dict:
        """Evaluate ``policy`` on the protocol's curve subset; the curve point, with the mean
        return and ``extra`` diagnostics."""
        outs = evaluate(env, policy, self.curve_seeds)
        return curve_point(train_episodes, [o.success for o in outs],
                           mean_return=float(np.mean([o.ret for o in outs])), **extra)


class Method(ABC):
    """A named, documented configuration of a baseline."""

    config_class: ClassVar[type]
    policy_class: ClassVar[str | None] = None
    """Name in ``resbench.baselines.methods.POLICY_LOADERS`` of the loader of this method's
    saved policies (None: its policies are not saved)."""

    def __init__(self, config: Any):
        if not isinstance(config, self.config_class):
            raise TypeError(f"{type(self).__name__} needs a {self.config_class.__name__}")
        self.config = config

    @abstractmethod
    def train(self, ctx: RunContext) -> Trained:
        """Train for ``ctx.train_episodes`` episodes (nothing for a fixed method) and return the
        final policy; the runner scores it under the protocol."""

    def fingerprint_episodes(self, max_episode_steps: int) -> int:
        """Training episodes of this learner's fingerprint run (``resbench.results.fingerprint``):
        the fewest whose run includes a few of its updates, so that the replay touches the
        update's numbers. This default, 2, suits a learner that updates within every episode;
        a learner with a warm-up or long rollouts says how many it needs."""
        return 2


def start_pose(obs: np.ndarray) -> Pose:
    """The tip pose (target frame) in an object-centric observation ``[p(3), q(4), ...]``."""
    return Pose(np.asarray(obs[:3], dtype=float), np.asarray(obs[3:7], dtype=float))


def rollout(env: gym.Env, policy: Policy, seed: int, index: int) -> EpisodeOutcome:
    """Run one episode of ``policy(obs, step) -> action`` from ``env.reset(seed=seed)``."""
    obs, info = env.reset(seed=seed)
    ret, steps = 0.0, 0
    done = False
    while not done:
        obs, r, terminated, truncated, info = env.step(policy(obs, steps))
        ret += r
        steps += 1
        done = terminated or truncated
    return EpisodeOutcome(index=index, seed=seed, success=bool(info["success"]), ret=float(ret),
                          length=steps, metrics=final_metrics(info))


def evaluate(env: gym.Env, policy: Policy, seeds: list[int],
             progress: Callable[[int, int, str], None] | None = None) -> list[EpisodeOutcome]:
    """One episode of ``policy`` per reset seed, in order."""
    outs: list[EpisodeOutcome] = []
    for i, s in enumerate(seeds):
        outs.append(rollout(env, policy, s, i))
        if progress is not None:
            progress(i + 1, len(seeds), f"eval success {sum(o.success for o in outs)}/{i + 1}")
    return outs


def evaluate_batched(envs, policy: Policy, seeds: list[int],
                     progress: Callable[[int, int, str], None] | None = None
                     ) -> list[EpisodeOutcome]:
    """What ``evaluate`` gives — one episode of ``policy`` per reset seed, the outcomes in the
    seeds' order — with the episodes spread over the envs of ``envs`` (an
    ``resbench.baselines.envs.batch.EnvBatch``, or a ``WorkerPool`` whose worker processes
    step their envs in parallel): each env takes the next seed as its episode ends, and every
    step sends each running env's action at once. ``policy`` is called once per env and step
    with that env's observation and step index, exactly as ``rollout`` calls it, so it must be
    stateless (``policy.stateless``: its action depends on ``(obs, step)`` alone): episodes of
    different seeds interleave. The suite's episodes depend on their seed and actions only,
    not on the episodes an env ran before, so the outcomes are ``evaluate``'s (tested)."""
    if not getattr(policy, "stateless", False):
        raise ValueError(f"{type(policy).__name__} is not marked stateless (policy.stateless = "
                         f"True), so its episodes cannot interleave; use evaluate")
    n = envs.num_envs
    queue = list(enumerate(seeds))[::-1]
    running: list[list | None] = [None] * n     # per env: [index, seed, steps, return]
    outs: dict[int, EpisodeOutcome] = {}
    obs: list = [None] * n

    def start(free: list[int]) -> None:
        seeds_now: list[int | None] = [None] * n
        for j in free:
            if queue:
                index, seed = queue.pop()
                running[j], seeds_now[j] = [index, seed, 0, 0.0], seed
        if any(s is not None for s in seeds_now):
            for j, o in enumerate(envs.episode_reset(seeds_now)):
                if o is not None:
                    obs[j] = o

    start(list(range(n)))
    while any(r is not None for r in running):
        actions = [None if r is None else policy(obs[j], r[2]) for j, r in enumerate(running)]
        ended = []
        for j, res in enumerate(envs.episode_step(actions)):
            if res is None:
                continue
            o, r, done, success, metrics = res
            ep = running[j]
            ep[2] += 1
            ep[3] += r
            obs[j] = o
            if done:
                outs[ep[0]] = EpisodeOutcome(index=ep[0], seed=ep[1], success=success,
                                             ret=float(ep[3]), length=ep[2], metrics=metrics)
                running[j] = None
                ended.append(j)
                if progress is not None:
                    progress(len(outs), len(seeds), f"eval success "
                             f"{sum(x.success for x in outs.values())}/{len(outs)}")
        if ended:
            start(ended)
    return [outs[i] for i in range(len(seeds))]


def curve_point(train_episodes: int, successes: list[bool], **extra: float) -> dict:
    """One learning-curve point: ``{"train_episodes", "success_rate", "eval_episodes", ...}``."""
    if not successes:
        raise ValueError("a curve point needs at least one evaluation episode")
    return {"train_episodes": int(train_episodes),
            "success_rate": sum(map(bool, successes)) / len(successes),
            "eval_episodes": len(successes), **extra}


_STANDARD_INFO = {"success", "fail", "success_possible"}


def final_metrics(info: dict) -> dict:
    """The numeric entries of a task's info beyond ``success`` and ``fail``, as finite floats
    (a non-finite value, e.g. of a diverged simulation, is left out). Keys starting with ``_``
    are the task's private per-step values (e.g. the reference it passes to its reward), not
    end-of-episode metrics, and are left out too."""
    return {k: float(v) for k, v in info.items()
            if k not in _STANDARD_INFO and not k.startswith("_")
            and isinstance(v, (int, float, np.floating))
            and not isinstance(v, bool) and np.isfinite(v)}
