"""Collect a scripted teacher's demonstrations into an HDF5 dataset (``demos.dataset``).

One env, one teacher (``TaskSpec.teacher_entry_point``: ``f(task) -> Teacher``), one episode per
reset seed. Episode ``i`` runs::

    env.reset(seed=seeds[i])
    strategy = given, or uniform over teacher.strategies           # strategy rng
    teacher.reset(env, strategy, plan rng)
    for step t = 0, 1, ... until terminated or truncated:
        a_t  = teacher.act(env, t)                                  # noise-free
        ã_t  = clip(a_t + ε_t, low, high),  ε_t ~ N(0, noise² I)    # noise rng
        env.step(ã_t)

and records o_0..o_T, the *executed* actions ã_t, rewards, gymnasium's flags, the wrist position
``task.wrist_position(engine)`` (a task hook, (3,) world frame, metres) at o_0..o_T, and the
episode's seed, strategy, noise, return, length and final ``info["success"]``. ``clip`` applies
the action space's bounds where they are finite (a Box with ±inf bounds leaves ã_t = a_t + ε_t):
an env never executes, and a dataset never records, an action outside its space — the
noise-free label ``teacher_actions`` is ``clip(a_t, low, high)`` too (a teacher may command a
joint past its limit, as test-tube-rack's thumb synergy does: 1.4 rad against 1.396).

Randomness
----------
Per episode, three generators derive from its reset seed with ``np.random.SeedSequence``, so
an episode depends on its seed (and the noise) only — never on the episodes before it, on a
resume, or on whether the strategy was sampled or given::

    strategy rng = SeedSequence(seed,                spawn_key=(0,))
    plan rng     = SeedSequence(seed,                spawn_key=(1,))
    noise rng    = SeedSequence([seed, bits(noise)], spawn_key=(2,))

``bits(noise)`` is the IEEE-754 bit pattern of the float64 noise std: two noise levels draw
independent ε, while the strategy and the teacher's plan of a seed are the same at every noise
level (so datasets of one seed set at several noise levels differ in their noise only, up to
the teacher's reaction to the state the noise led to).

Resume
------
Episodes go to a ``DatasetWriter`` (crash-safe, ``commit_every`` per durable shard). Calling
``collect_dataset`` again with the same arguments continues after the episodes already in the
file (a finished dataset is returned as it is); its ``env_info`` and ``collector`` must be the
stored ones, and the stored episodes' seeds must be ``seeds[:n_done]``.
"""

from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from resbench.core.config import to_dict
from resbench.tasks.demos.dataset import (DatasetError, DatasetWriter, EpisodeData,
                                          load_dataset, partial_dir, sidecar_path)
from resbench.tasks.demos.teacher import Teacher, check_strategy

COLLECTOR = "resbench.tasks.demos.collect"
"""``collector.collector`` of a dataset written here."""
COLLECTOR_VERSION = 4
"""Bump when what an episode holds for given seeds changes (the loop, the rng derivation, the
engines' reset semantics): a dataset of another version is then another collection (never
resumed or reused). 3: SAPIEN resets into a fresh PhysX scene, so on SAPIEN an episode after the
first of a collection is now the one a freshly built env gives (it used to depend on the
episodes before it). 4: the noise-free labels are clipped to the action space."""
TEACHER_VERSION_ATTR = "TEACHER_VERSION"
"""A teacher factory's module may define this integer, bumped when its demonstrations change;
it is part of ``collector`` (default 0), so a changed teacher never reuses a cached dataset."""
RNG_DERIVATION = ("per episode: strategy SeedSequence(seed, spawn_key=(0,)), plan "
                  "SeedSequence(seed, spawn_key=(1,)), noise SeedSequence([seed, "
                  "float64 bits of noise], spawn_key=(2,))")

Progress = Callable[[int, int, str], None]


class CollectionError(ValueError):
    """A task cannot be collected from (no teacher, no wrist hook) or bad collection inputs."""


# ----------------------------------------------------------------------------- identity
def seeds_digest(seeds: Sequence[int]) -> str:
    """SHA-256 of the seed list as canonical JSON (``[s0,s1,...]``)."""
    return hashlib.sha256(json.dumps([int(s) for s in seeds], separators=(",", ":"))
                          .encode()).hexdigest()


def _check_inputs(n: int, noise: float, seeds: Sequence[int], commit_every: int) -> list[int]:
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise CollectionError(f"n must be an integer ≥ 1 (episodes to collect), got {n!r}")
    if isinstance(noise, bool) or not isinstance(noise, (int, float, np.floating)) \
            or not math.isfinite(noise) or noise < 0:
        raise CollectionError(f"noise must be a finite number ≥ 0 (the std of the action "
                              f"noise, in the action's units), got {noise!r}")
    if isinstance(commit_every, bool) or not isinstance(commit_every, int) or commit_every < 1:
        raise CollectionError(f"commit_every must be an integer ≥ 1, got {commit_every!r}")
    seeds = list(seeds)
    if len(seeds) != n:
        raise CollectionError(f"give one reset seed per episode: n = {n} but {len(seeds)} "
                              f"seeds (e.g. Protocol.train_seeds(root, n))")
    bad = [s for s in seeds if isinstance(s, bool) or not isinstance(s, (int, np.integer))
           or s < 0]
    if bad:
        raise CollectionError(f"seeds must be integers ≥ 0, got {bad[:3]}")
    seeds = [int(s) for s in seeds]
    if len(set(seeds)) != len(seeds):
        raise CollectionError("seeds repeat: two episodes of one seed would be the same start "
                              "state with the same noise; give distinct seeds")
    return seeds


def no_teacher_error(spec) -> CollectionError:
    """The error for task ``spec`` (a ``TaskSpec``) having no scripted teacher."""
    return CollectionError(
        f"task {spec.id} has no scripted teacher (its TaskSpec.teacher_entry_point is empty), "
        f"so no teacher dataset can be collected for it"
        + (f"; its demonstrations come from {spec.demos_entry_point} (`benchmark demos "
           f"{spec.id}` writes them)" if spec.demos_entry_point else ""))


def teacher_factory(spec) -> Callable:
    """The teacher factory ``f(task) -> Teacher`` of task ``spec`` (a ``TaskSpec``);
    ``CollectionError`` if the task has none."""
    from resbench.core.entry_points import load_entry_point
    if not spec.teacher_entry_point:
        raise no_teacher_error(spec)
    return load_entry_point(spec.teacher_entry_point)


def _teacher_version(spec) -> int:
    import importlib
    module = importlib.import_module(spec.teacher_entry_point.partition(":")[0])
    return int(getattr(module, TEACHER_VERSION_ATTR, 0))


def collection_info(spec, task, backend: str, n: int, noise: float, seeds: Sequence[int],
                    strategy: str | None = None, seed_source: str | None = None
                    ) -> tuple[dict, dict]:
    """``(env_info, collector)`` of a collection (what the sidecar stores and a resume
    compares), for the resolved ``spec`` and the built ``task`` (no engine is needed).

    ``env_info``: task id, backend and engine version, the resolved ``TaskSpec`` dict, the full
    task config, the observation shape and the action space (shape, bounds; null where
    infinite), ``max_episode_steps``, the physics step ``physics_dt`` (s), the
    ``control_substeps`` per policy step and the policy rate (Hz). The task's code is not
    hashed: a change of what a task or its teacher does must bump the teacher module's
    ``TEACHER_VERSION``.
    ``collector``: this module and its version, the teacher entry point and version, the noise,
    the strategy setting (a name, or None: sampled uniformly), n, and the seeds (first seed,
    SHA-256 of the list, ``seed_source``: how the caller derived them), plus the rng derivation.
    """
    from resbench.tasks.sim import engine_version
    seeds = [int(s) for s in seeds]
    act = task.action_space
    finite = lambda x: [float(v) if math.isfinite(v) else None  # noqa: E731
                        for v in np.asarray(x, np.float64).ravel()]
    env_info = {
        "task_id": spec.id, "backend": backend, "engine_version": engine_version(backend),
        "task_spec": spec.to_dict(), "task_config": to_dict(task.config),
        "observation_shape": list(task.observation_space.shape),
        "action_space": {"shape": list(act.shape), "low": finite(act.low),
                         "high": finite(act.high)},
        "max_episode_steps": int(task.max_episode_steps),
        "physics_dt": float(task.physics_dt), "control_substeps": int(task.control_substeps),
        "policy_rate_hz": 1.0 / (float(task.physics_dt) * int(task.control_substeps)),
    }
    collector = {
        "collector": COLLECTOR, "version": COLLECTOR_VERSION,
        "teacher": spec.teacher_entry_point, "teacher_version": _teacher_version(spec),
        "noise": float(noise), "strategy": strategy, "n": int(n),
        "seeds": {"first": seeds[0] if seeds else None, "sha256": seeds_digest(seeds),
                  "source": seed_source},
        "rng": RNG_DERIVATION,
    }
    return env_info, collector


def dataset_info(task_id: str, backend: str, n: int, noise: float, seeds: Sequence[int],
                 overrides: dict | None = None, strategy: str | None = None,
                 seed_source: str | None = None) -> tuple[dict, dict]:
    """``collection_info`` of ``collect_dataset(task_id, backend, ..., overrides)`` without
    building an engine (e.g. to name a cache entry by their hash)."""
    from resbench.tasks.env import make_task
    from resbench.tasks.sim import check_engine_name
    check_engine_name(backend)
    spec, task = make_task(task_id, overrides)
    teacher_factory(spec)
    seeds = _check_inputs(n, noise, seeds, 1)
    return collection_info(spec, task, backend, n, noise, seeds, strategy, seed_source)


# ----------------------------------------------------------------------------- episodes
def episode_rngs(seed: int, noise: float) -> tuple[np.random.Generator, np.random.Generator,
                                                   np.random.Generator]:
    """``(strategy rng, plan rng, noise rng)`` of the episode of reset seed ``seed`` (module
    docstring)."""
    bits = int(np.float64(noise).view(np.uint64))
    return (np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(0,))),
            np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(1,))),
            np.random.default_rng(np.random.SeedSequence([seed, bits], spawn_key=(2,))))


def _wrist(task, engine) -> np.ndarray:
    w = np.asarray(task.wrist_position(engine), dtype=np.float64)
    if w.shape != (3,):
        raise CollectionError(f"{type(task).__name__}.wrist_position returned shape {w.shape}, "
                              f"expected (3,) (world frame, metres)")
    return w


def run_episode(env, teacher: Teacher, seed: int, noise: float,
                strategy: str | None = None) -> EpisodeData:
    """One demonstration from ``env.reset(seed=seed)`` (module docstring): the teacher's
    actions plus N(0, noise²) noise, clipped to the action space's finite bounds."""
    strategy_rng, plan_rng, noise_rng = episode_rngs(seed, noise)
    if strategy is None:
        strategy = teacher.strategies[int(strategy_rng.integers(len(teacher.strategies)))]
    obs, info = env.reset(seed=seed)
    teacher.reset(env, strategy, plan_rng)
    space = env.action_space
    low, high = np.asarray(space.low, np.float64), np.asarray(space.high, np.float64)
    task, engine = env.task, env.engine
    observations, wrists = [np.asarray(obs)], [_wrist(task, engine)]
    actions, clean, rewards, terminated, truncated = [], [], [], [], []
    step, done = 0, False
    while not done:
        a = np.asarray(teacher.act(env, step), dtype=np.float64)
        if a.shape != space.shape:
            raise CollectionError(f"{type(teacher).__name__}.act returned shape {a.shape} at "
                                  f"step {step}, expected the action space's {space.shape}")
        executed = np.clip(a + noise_rng.normal(0.0, noise, a.shape), low, high)
        obs, r, term, trunc, info = env.step(executed)
        observations.append(np.asarray(obs))
        wrists.append(_wrist(task, engine))
        actions.append(executed)
        clean.append(np.clip(a, low, high))      # the label, inside the space as executed
        rewards.append(r)
        terminated.append(term)
        truncated.append(trunc)
        step += 1
        done = term or trunc
    return EpisodeData(obs=np.stack(observations), actions=np.stack(actions),
                       teacher_actions=np.stack(clean), rewards=np.asarray(rewards), terminated=np.asarray(terminated),
                       truncated=np.asarray(truncated), wrist=np.stack(wrists), seed=seed,
                       success=bool(info["success"]), strategy=strategy, noise=float(noise))


def _rate_msg(successes: int, done: int) -> str:
    if not done:
        return "teacher success -"
    return f"teacher success {successes}/{done} ({100 * successes / done:.0f}%)"


def _check_done_seeds(episodes: list[dict], seeds: list[int], path: Path) -> None:
    stored = [int(e["seed"]) for e in episodes]
    if len(stored) > len(seeds) or stored != seeds[:len(stored)]:
        k = next((i for i, (a, b) in enumerate(zip(stored, seeds)) if a != b), len(seeds))
        raise DatasetError(f"{path}: its {len(stored)} episodes were reset from other seeds "
                           f"than these (first difference at episode {k}); it belongs to "
                           f"another collection — write to another path")


def _finished(path: Path, env_info: dict, collector: dict, n: int) -> bool:
    """Whether ``path`` is this collection, finished (then nothing is written)."""
    if not path.exists() or partial_dir(path).exists() or not sidecar_path(path).exists():
        return False
    ds = load_dataset(path)
    canon = lambda x: json.dumps(x, sort_keys=True)  # noqa: E731
    return canon(ds.env_info) == canon(json.loads(json.dumps(env_info))) and \
        canon(ds.collector) == canon(json.loads(json.dumps(collector))) and len(ds) == n


# ----------------------------------------------------------------------------- collection
def collect_dataset(task_id: str, backend: str, out_path: Path | str, n: int, noise: float,
                    seeds: list[int], overrides: dict | None = None,
                    strategy: str | None = None, progress: Progress | None = None,
                    commit_every: int = 10, seed_source: str | None = None) -> Path:
    """Collect ``n`` teacher episodes of ``task_id`` on ``backend`` into ``out_path``
    (``<name>.h5`` + ``<name>.json``) and return ``out_path``.

    Args:
        task_id: task id or alias; the task must have a teacher (``teacher_entry_point``) and
            a ``wrist_position(engine) -> (3,)`` hook.
        backend: engine name.
        out_path: the dataset's ``.h5`` path; an unfinished collection there is resumed, a
            finished one of the same collection returned untouched.
        n: episodes; ``seeds``: their reset seeds (n distinct integers ≥ 0; the benchmark
            uses the protocol's training stream, ``Protocol.train_seeds(root, n)``).
        noise: std of the Gaussian action noise (≥ 0, the action's units).
        overrides: task-config overrides.
        strategy: one of the teacher's strategies for every episode; None samples one per
            episode uniformly.
        progress: ``progress(done, n, message)`` after each episode (and once at the start),
            the message holding the running teacher success rate.
        commit_every: episodes per durable shard (a kill loses at most that many).
        seed_source: how the caller derived ``seeds`` (stored in ``collector``).

    Raises ``CollectionError`` for a task without teacher or wrist hook or bad inputs, and
    ``DatasetError`` if ``out_path`` holds another collection (nothing is changed then).
    """
    from resbench.tasks.env import TaskEnv, make_task
    from resbench.tasks.sim import check_engine_name
    check_engine_name(backend)
    seeds = _check_inputs(n, noise, seeds, commit_every)
    out_path = Path(out_path)
    spec, probe = make_task(task_id, overrides)     # no engine yet: checks and identity first
    factory = teacher_factory(spec)
    if backend not in spec.engines:
        raise CollectionError(f"task {spec.id} does not support engine {backend!r}; it "
                              f"supports {', '.join(spec.engines)}")
    if not callable(getattr(probe, "wrist_position", None)):
        raise CollectionError(
            f"task {spec.id} ({type(probe).__name__}) has no wrist_position(engine) hook; a "
            f"dataset records the wrist trajectory — define wrist_position(self, engine) -> "
            f"(3,) wrist position, world frame, metres")
    env_info, collector = collection_info(spec, probe, backend, n, noise, seeds, strategy,
                                          seed_source)
    if _finished(out_path, env_info, collector, n):   # e.g. a cache hit: no engine is built
        ds = load_dataset(out_path)
        _check_done_seeds(ds.episodes, seeds, out_path)
        if progress is not None:
            progress(n, n, _rate_msg(sum(e["success"] for e in ds.episodes), n))
        return out_path
    env = TaskEnv(task_id, backend, overrides)
    try:
        teacher = factory(env.task)
        if not isinstance(teacher, Teacher):
            raise CollectionError(f"{spec.teacher_entry_point} returned a "
                                  f"{type(teacher).__name__}, not a Teacher")
        if not teacher.strategies:
            raise CollectionError(f"{type(teacher).__name__} has no strategies")
        if strategy is not None:
            try:
                check_strategy(teacher, strategy)
            except ValueError as e:
                raise CollectionError(str(e)) from None
        with DatasetWriter(out_path, env_info, collector, commit_every=commit_every) as writer:
            done = writer.episodes
            _check_done_seeds(done, seeds, out_path)
            successes = sum(bool(e["success"]) for e in done)
            if progress is not None:
                progress(writer.n_done, n, _rate_msg(successes, writer.n_done))
            for i in range(writer.n_done, n):
                ep = run_episode(env, teacher, seeds[i], noise, strategy)
                writer.append(ep)
                successes += ep.success
                if progress is not None:
                    progress(i + 1, n, _rate_msg(successes, i + 1))
    finally:
        env.close()
    return out_path
