"""Envs stepped in batches: in this process (``EnvBatch``) or in worker processes (``WorkerPool``).

The process-level half of ``resbench.baselines.envs.rsl_vec_env`` (see its docstring for the step
semantics). This module imports neither torch nor rsl_rl, so a worker process (``multiprocessing``
"spawn" context) starts in well under a second plus its engine. The env factory travels as JSON,
never pickled: an ``EnvSpec`` (``resbench.tasks.env``: the task class's entry point, config, engine
— what the runner's ``RunContext.make_env`` is), or a module-level function by name with a
``functools.partial``'s JSON arguments (e.g. a test's toy env); the wrist hook by name. Anything
else is refused with what to pass instead. Messages are ``(command, data)`` over one ``Pipe`` per
worker; a worker answers ``("ok", result)`` or ``("error", traceback)``, which the pool raises as
``RuntimeError``.
"""

from __future__ import annotations

import functools
import json
import multiprocessing as mp
import traceback
from dataclasses import dataclass
from typing import Callable, Sequence

import gymnasium as gym
import numpy as np

EnvFactory = Callable[[], gym.Env]
WristFn = Callable[[gym.Env], np.ndarray]
SeedFn = Callable[[int, int], int]
"""``reset_seed(env_index, episode_index_of_that_env) -> seed``."""


def task_wrist(env: gym.Env) -> np.ndarray:
    """The wrist position of a ``TaskEnv``: ``task.wrist_position(engine)``, (3,) world, m —
    the same hook the demonstration collector records (``resbench.tasks.demos.collect``)."""
    base = env.unwrapped
    return np.asarray(base.task.wrist_position(base.engine), dtype=np.float64)


@dataclass(frozen=True)
class StepResult:
    """What an ``EnvBatch`` step returns for its n envs (numpy, picklable)."""

    obs: np.ndarray
    """(n, obs_dim) float32: observations after the step (after an auto-reset where done)."""
    wrist: np.ndarray
    """(n, 3) float32: wrist positions in the states of ``obs``."""
    rewards: np.ndarray
    """(n,) float64."""
    terminated: np.ndarray
    """(n,) bool."""
    truncated: np.ndarray
    """(n,) bool."""
    success: np.ndarray
    """(n,) bool: ``info["success"]`` of the step (meaningful where the episode ended)."""


class EnvBatch:
    """``n`` envs in this process, stepped in order, auto-resetting (module docstring)."""

    def __init__(self, make_env: EnvFactory, n: int, wrist_of: WristFn | None = task_wrist,
                 end_lost: bool = False):
        if n < 1:
            raise ValueError(f"an EnvBatch needs n >= 1 envs, got {n}")
        self.envs = [make_env() for _ in range(n)]
        self.wrist_of = wrist_of
        self.end_lost = bool(end_lost)
        """End an episode (``terminated``) at the step whose ``info["success_possible"]`` is
        False: it can no longer succeed (``resbench.tasks.base.Task.evaluate``)."""
        space = self.envs[0].observation_space
        self.obs_dim = int(np.prod(space.shape))
        self.act_dim = int(np.prod(self.envs[0].action_space.shape))

    @property
    def num_envs(self) -> int:
        """Envs in the batch."""
        return len(self.envs)

    def _lost(self, info: dict) -> bool:
        """With ``end_lost``: the step's episode can no longer succeed, so it ends here."""
        return self.end_lost and not info.get("success_possible", True)

    def _wrist(self, env: gym.Env) -> np.ndarray:
        return np.zeros(3) if self.wrist_of is None else self.wrist_of(env)

    def reset(self, seeds: Sequence[int]) -> tuple[np.ndarray, np.ndarray]:
        """Reset env j with ``seeds[j]``; (obs (n, obs_dim), wrist (n, 3)) float32."""
        obs, wrist = [], []
        for env, s in zip(self.envs, seeds, strict=True):
            o, _ = env.reset(seed=int(s))
            obs.append(np.asarray(o, dtype=np.float32).ravel())
            wrist.append(self._wrist(env))
        return np.stack(obs), np.asarray(wrist, dtype=np.float32)

    def step(self, actions: np.ndarray, next_seeds: Sequence[int]) -> StepResult:
        """Step env j with ``actions[j]``; an env whose episode ends is reset with
        ``next_seeds[j]`` and its returned observation is the new episode's first."""
        n = len(self.envs)
        obs = np.empty((n, self.obs_dim), np.float32)
        wrist = np.empty((n, 3), np.float32)
        rew, term, trunc, succ = np.empty(n), np.zeros(n, bool), np.zeros(n, bool), \
            np.zeros(n, bool)
        for j, env in enumerate(self.envs):
            o, r, te, tr, info = env.step(np.asarray(actions[j], dtype=np.float64))
            te = te or self._lost(info)
            rew[j], term[j], trunc[j] = r, te, tr
            succ[j] = bool(info.get("success", False))
            if te or tr:
                o, _ = env.reset(seed=int(next_seeds[j]))
            obs[j] = np.asarray(o, dtype=np.float32).ravel()
            wrist[j] = self._wrist(env)
        return StepResult(obs, wrist, rew, term, trunc, succ)

    def replay(self, episodes: Sequence[tuple[int, Sequence[Sequence[float]]]]
               ) -> tuple[np.ndarray, np.ndarray]:
        """Bring env j back to where its current episode stood: reset it with
        ``episodes[j][0]`` and step the actions ``episodes[j][1]`` again (each as ``step``
        gives it, float64). Episodes are deterministic given seed and actions, so this is the
        same state; (obs, wrist) as ``reset``."""
        obs, wrist = [], []
        for env, (seed, actions) in zip(self.envs, episodes, strict=True):
            o, _ = env.reset(seed=int(seed))
            for a in actions:
                o, _, te, tr, info = env.step(np.asarray(np.asarray(a, np.float32),
                                                         np.float64))
                if te or tr or self._lost(info):
                    raise ValueError(f"replaying the episode of seed {seed}: it ended after "
                                     f"{len(actions)} actions or fewer, so it was not in flight")
            obs.append(np.asarray(o, dtype=np.float32).ravel())
            wrist.append(self._wrist(env))
        return np.stack(obs), np.asarray(wrist, dtype=np.float32)

    def episode_reset(self, seeds: Sequence[int | None]) -> list[np.ndarray | None]:
        """Evaluation: reset env j with ``seeds[j]`` (None: leave env j alone); env j's first
        observation as the env returns it (no cast), None where it was left alone."""
        return [None if s is None else env.reset(seed=int(s))[0]
                for env, s in zip(self.envs, seeds, strict=True)]

    def episode_step(self, actions: Sequence[np.ndarray | None]) -> list[tuple | None]:
        """Evaluation: step env j with ``actions[j]`` (None: leave env j alone), with no
        auto-reset and no early end (``end_lost`` is for training; an evaluation episode runs
        until the env ends it). Per env ``(obs, reward, done, success, metrics)``, the
        observation as the env returns it, ``success`` and ``metrics``
        (``resbench.baselines.base.final_metrics``) from the step's info; None where the env
        was left alone."""
        from resbench.baselines.base import final_metrics
        out: list[tuple | None] = []
        for env, a in zip(self.envs, actions, strict=True):
            if a is None:
                out.append(None)
                continue
            o, r, te, tr, info = env.step(a)
            done = bool(te or tr)
            out.append((o, float(r), done, bool(info["success"]) if done else False,
                        final_metrics(info) if done else {}))
        return out

    def close(self) -> None:
        for env in self.envs:
            env.close()


def _ref(fn, what: str) -> str:
    """``"module:qualname"`` of a module-level function (a worker imports it by that name)."""
    name = f"{getattr(fn, '__module__', None)}:{getattr(fn, '__qualname__', '')}"
    try:
        from resbench.core.entry_points import load_entry_point
        ok = "<" not in name and load_entry_point(name) is fn
    except (ImportError, ValueError):
        ok = False
    if not ok:
        raise ValueError(f"{what} {fn!r} cannot reach a worker process: worker processes get "
                         f"data only, so it must be an EnvSpec, a module-level function, or a "
                         f"functools.partial of one with JSON arguments; or keep the envs in "
                         f"this process (workers=0)")
    return name


def _payload(make_env: EnvFactory, n: int, wrist_of: WristFn | None,
             end_lost: bool = False) -> str:
    """What a worker needs to build its envs, as JSON text (nothing pickled): an ``EnvSpec``,
    or a module-level function by name (with a ``functools.partial``'s JSON arguments), and
    the wrist hook by name."""
    from resbench.tasks.env import EnvSpec
    if isinstance(make_env, EnvSpec):
        env = {"spec": make_env.to_json()}
    elif isinstance(make_env, functools.partial):
        env = {"call": _ref(make_env.func, "env factory"), "args": list(make_env.args),
               "kwargs": dict(make_env.keywords)}
    else:
        env = {"call": _ref(make_env, "env factory"), "args": [], "kwargs": {}}
    wrist = None if wrist_of is None else _ref(wrist_of, "wrist function")
    try:
        return json.dumps({"env": env, "n": int(n), "wrist": wrist, "end_lost": end_lost})
    except TypeError as e:
        raise ValueError(f"the env factory's arguments must be JSON data to reach a worker "
                         f"process ({e})") from None


def _unpack(payload: str) -> tuple[EnvFactory, int, WristFn | None, bool]:
    from resbench.tasks.env import EnvSpec
    from resbench.core.entry_points import load_entry_point
    d = json.loads(payload)
    env = d["env"]
    make_env = EnvSpec.from_json(env["spec"]) if "spec" in env else \
        functools.partial(load_entry_point(env["call"]), *env["args"], **env["kwargs"])
    return (make_env, int(d["n"]), None if d["wrist"] is None else load_entry_point(d["wrist"]),
            bool(d["end_lost"]))


def _worker(conn, payload: str) -> None:
    """A worker process: build its ``EnvBatch`` and answer ``(command, data)`` messages with
    ``("ok", result)`` or ``("error", traceback)``."""
    batch = None
    try:
        make_env, n, wrist_of, end_lost = _unpack(payload)
        batch = EnvBatch(make_env, n, wrist_of, end_lost)
        conn.send(("ok", (batch.obs_dim, batch.act_dim)))
        while True:
            cmd, data = conn.recv()
            if cmd == "reset":
                conn.send(("ok", batch.reset(data)))
            elif cmd == "step":
                conn.send(("ok", batch.step(*data)))
            elif cmd == "replay":
                conn.send(("ok", batch.replay(data)))
            elif cmd == "episode_reset":
                conn.send(("ok", batch.episode_reset(data)))
            elif cmd == "episode_step":
                conn.send(("ok", batch.episode_step(data)))
            elif cmd == "close":
                break
            else:
                raise ValueError(f"unknown worker command {cmd!r}")
    except (EOFError, KeyboardInterrupt):
        pass
    except BaseException:  # report anything to the parent, which raises it
        try:
            conn.send(("error", traceback.format_exc()))
        except (BrokenPipeError, OSError):
            pass
    finally:
        if batch is not None:
            batch.close()
        conn.close()


class WorkerPool:
    """``len(sizes)`` worker processes, worker w holding ``sizes[w]`` envs (module docstring)."""

    def __init__(self, make_env: EnvFactory, sizes: Sequence[int],
                 wrist_of: WristFn | None = task_wrist, end_lost: bool = False):
        ctx = mp.get_context("spawn")
        self.sizes = list(sizes)
        self.conns, self.procs = [], []
        try:
            for n in self.sizes:
                parent, child = ctx.Pipe()
                payload = _payload(make_env, n, wrist_of, end_lost)
                p = ctx.Process(target=_worker, args=(child, payload), daemon=True)
                p.start()
                child.close()
                self.conns.append(parent)
                self.procs.append(p)
            dims = [self._recv(w) for w in range(len(self.conns))]
        except BaseException:
            self.close()
            raise
        self.obs_dim, self.act_dim = dims[0]

    @property
    def num_envs(self) -> int:
        """Envs over all workers."""
        return sum(self.sizes)

    def _recv(self, w: int):
        try:
            status, data = self.conns[w].recv()
        except EOFError:
            raise RuntimeError(f"env worker {w} died (exit code {self.procs[w].exitcode})") \
                from None
        if status == "error":
            raise RuntimeError(f"env worker {w} failed:\n{data}")
        return data

    def _split(self, x: Sequence) -> list:
        out, start = [], 0
        for n in self.sizes:
            out.append(x[start:start + n])
            start += n
        return out

    def reset(self, seeds: Sequence[int]) -> tuple[np.ndarray, np.ndarray]:
        for conn, s in zip(self.conns, self._split(list(seeds))):
            conn.send(("reset", s))
        parts = [self._recv(w) for w in range(len(self.conns))]
        return np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts])

    def replay(self, episodes: Sequence) -> tuple[np.ndarray, np.ndarray]:
        for conn, part in zip(self.conns, self._split(list(episodes))):
            conn.send(("replay", part))
        parts = [self._recv(w) for w in range(len(self.conns))]
        return np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts])

    def step(self, actions: np.ndarray, next_seeds: Sequence[int]) -> StepResult:
        for conn, a, s in zip(self.conns, self._split(actions), self._split(list(next_seeds))):
            conn.send(("step", (a, s)))
        parts = [self._recv(w) for w in range(len(self.conns))]
        return StepResult(*(np.concatenate([getattr(p, f) for p in parts]) for f in
                            ("obs", "wrist", "rewards", "terminated", "truncated", "success")))

    def _each(self, cmd: str, items: Sequence) -> list:
        """Send worker w its part of ``items`` with ``cmd``; the parts' answers, concatenated."""
        parts = self._split(list(items))
        for conn, part in zip(self.conns, parts):
            conn.send((cmd, part))
        return [x for w in range(len(self.conns)) for x in self._recv(w)]

    def episode_reset(self, seeds: Sequence[int | None]) -> list[np.ndarray | None]:
        """``EnvBatch.episode_reset`` over the workers' envs."""
        return self._each("episode_reset", seeds)

    def episode_step(self, actions: Sequence[np.ndarray | None]) -> list[tuple | None]:
        """``EnvBatch.episode_step`` over the workers' envs (all of them step in parallel)."""
        return self._each("episode_step", actions)

    def close(self) -> None:
        for conn in self.conns:
            try:
                conn.send(("close", None))
            except (BrokenPipeError, OSError):
                pass
        for p in self.procs:
            p.join(timeout=10)
            if p.is_alive():
                p.terminate()
                p.join()
        for conn in self.conns:
            conn.close()
        self.conns, self.procs = [], []


def split_envs(num_envs: int, workers: int) -> list[int]:
    """Envs per worker: ``num_envs`` as evenly as possible over ``workers`` (the first ones
    take one more), e.g. (5, 2) → [3, 2]."""
    if workers < 1 or num_envs < workers:
        raise ValueError(f"need 1 <= workers <= num_envs, got workers={workers}, "
                         f"num_envs={num_envs}")
    q, r = divmod(num_envs, workers)
    return [q + (w < r) for w in range(workers)]
