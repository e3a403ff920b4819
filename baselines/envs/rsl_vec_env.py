"""rsl_rl's ``VecEnv`` over gymnasium envs of the suite: a batch in one process, or worker processes.

``TaskVecEnv(make_env, num_envs, reset_seed, workers=0)`` runs ``num_envs`` envs built by
``make_env()`` (e.g. ``RunContext.make_env``: a ``resbench.tasks.env.TaskEnv``):

- ``workers = 0``: all of them in this process (``EnvBatch``), stepped one after another;
- ``workers = w >= 1``: ``w`` worker processes (``resbench.baselines.envs.batch.WorkerPool``:
  "spawn" context, the factory sent as JSON: an ``EnvSpec`` or a module-level function by name),
  each holding an ``EnvBatch`` of ``num_envs / w`` consecutive envs and answering over a
  ``Pipe``. One step sends every worker its actions first and then collects the answers, so
  the workers simulate in parallel.

Both modes give the same trajectories for the same actions (tested): env ``i``'s k-th episode
is reset with ``env.reset(seed=reset_seed(i, k))`` — its seeds are decided here, by index, not
by which env finished first.

Step semantics (rsl_rl's, IsaacLab-style auto-reset)::

    obs, rewards, dones, extras = venv.step(actions)        # actions (N, A) float tensor
    dones[i] = terminated_i or truncated_i                   # (N,) long
    extras["time_outs"][i] = truncated_i and not terminated_i  # (N,) long: bootstrap these
    extras["successes"][i] = done_i and info_i["success"]       # (N,) long: episodes that succeeded
    # env i that is done was reset at once: obs[i] is the first observation of its next episode

Observations are a ``TensorDict`` with ``batch_size=[N]`` and float32 groups
``"policy"`` (N, obs_dim): the env's observation, and ``"wrist"`` (N, 3): the task's wrist
position (``wrist_of(env)``, default ``task_wrist``: ``task.wrist_position(engine)``, world
frame, metres) in the same state, for the prior's uncertainty σ(s) (``resbench.baselines.
residual.uncertainty``). ``wrist_of=None`` gives zeros (envs without a wrist).

Episodes that ended are kept in ``completed`` (env index, seed, return, length, success) until
the caller drains it (``pop_completed``). ``sim_time_s`` accumulates the wall time of the
batched env steps (simulation + pipes), for the method's cost split.

``state()`` is the envs' state as JSON data (counters, and per env the current episode's seed,
return and actions); ``restore(state)`` replays each in-flight episode from its seed with its
actions, so a resumed training run continues exactly (``resbench.baselines.ppo``).
"""

from __future__ import annotations

import time

import gymnasium as gym
import numpy as np
import torch
from rsl_rl.env import VecEnv
from tensordict import TensorDict

from resbench.baselines.envs.batch import (
    EnvBatch, EnvFactory, SeedFn, WorkerPool, WristFn, split_envs, task_wrist)


class TaskVecEnv(VecEnv):
    """rsl_rl ``VecEnv`` over ``num_envs`` suite envs (module docstring)."""

    def __init__(self, make_env: EnvFactory, num_envs: int, reset_seed: SeedFn,
                 workers: int = 0, wrist_of: WristFn | None = task_wrist,
                 max_episode_length: int | None = None, end_lost: bool = False):
        """``make_env``: env factory (with ``workers`` >= 1: an ``EnvSpec``, a module-level
        function, or a ``functools.partial`` of one with JSON arguments);
        ``reset_seed(i, k)``: seed of env i's k-th episode; ``workers``: 0 = in-process, else the
        number of worker processes; ``max_episode_length``: policy steps per episode (default
        the first env's ``spec.max_episode_steps`` or its task's ``max_episode_steps``);
        ``end_lost``: end an episode where the task says it can no longer succeed
        (``EnvBatch``)."""
        self.num_envs: int = int(num_envs)
        """Number of envs N."""
        self.device: str = "cpu"
        """Tensors are on the CPU."""
        self.cfg: dict = {"num_envs": self.num_envs, "workers": workers}
        """Configuration (rsl_rl's logger reads ``env.cfg``)."""
        self.reset_seed = reset_seed
        self.workers = int(workers)
        if workers < 0:
            raise ValueError(f"workers must be >= 0, got {workers}")
        if workers == 0:
            self._backend = EnvBatch(make_env, self.num_envs, wrist_of, end_lost)
            if max_episode_length is None:
                max_episode_length = _episode_length(self._backend.envs[0])
        else:
            if max_episode_length is None:
                probe = make_env()
                try:
                    max_episode_length = _episode_length(probe)
                finally:
                    probe.close()
            self._backend = WorkerPool(make_env, split_envs(self.num_envs, workers), wrist_of,
                                       end_lost)
        self.num_actions: int = self._backend.act_dim
        """Action dimension A."""
        self.num_obs: int = self._backend.obs_dim
        """Observation dimension of the ``"policy"`` group."""
        self.max_episode_length: int = int(max_episode_length)
        """Policy steps per episode."""
        self.episode_length_buf: torch.Tensor = torch.zeros(self.num_envs, dtype=torch.long)
        """(N,) steps taken in each env's current episode."""
        self.episodes_started = np.zeros(self.num_envs, dtype=np.int64)
        """(N,) episodes each env has begun (the next one's index for ``reset_seed``)."""
        self.completed: list[dict] = []
        """Episodes ended since the last ``pop_completed``."""
        self.sim_time_s = 0.0
        """Wall time spent in batched env steps and resets (simulation + pipes), s."""
        self._returns = np.zeros(self.num_envs)
        self._seeds = np.zeros(self.num_envs, dtype=np.int64)
        self._actions: list[list[list[float]]] = [[] for _ in range(self.num_envs)]
        """Env i's actions of its current episode (for ``state`` / ``restore``)."""
        self._obs = self.reset()

    # -- rsl_rl's interface ----------------------------------------------------------------------
    def get_observations(self) -> TensorDict:
        """The current observations (groups ``"policy"`` and ``"wrist"``), batch size [N]."""
        return self._obs

    def step(self, actions: torch.Tensor) -> tuple[TensorDict, torch.Tensor, torch.Tensor, dict]:
        """Step every env with ``actions`` (N, A); see the module docstring."""
        a = actions.detach().cpu().numpy()
        if a.shape != (self.num_envs, self.num_actions):
            raise ValueError(f"actions must have shape ({self.num_envs}, {self.num_actions}), "
                             f"got {a.shape}")
        next_seeds = [self.reset_seed(i, int(k)) for i, k in enumerate(self.episodes_started)]
        t0 = time.perf_counter()
        res = self._backend.step(a, next_seeds)
        self.sim_time_s += time.perf_counter() - t0
        done = res.terminated | res.truncated
        self._returns += res.rewards
        self.episode_length_buf += 1
        for i, row in enumerate(a.tolist()):
            self._actions[i].append(row)
        for i in np.flatnonzero(done):
            self.completed.append({"env": int(i), "seed": int(self._seeds[i]),
                                   "return": float(self._returns[i]),
                                   "length": int(self.episode_length_buf[i]),
                                   "success": bool(res.success[i]),
                                   "terminated": bool(res.terminated[i])})
            self._returns[i] = 0.0
            self._seeds[i] = next_seeds[i]
            self.episodes_started[i] += 1
            self.episode_length_buf[i] = 0
            self._actions[i] = []
        self._obs = self._make_obs(res.obs, res.wrist)
        extras = {"time_outs": torch.from_numpy((res.truncated & ~res.terminated)
                                                .astype(np.int64)),
                  "successes": torch.from_numpy((done & res.success).astype(np.int64))}
        return (self._obs, torch.from_numpy(res.rewards.astype(np.float32)),
                torch.from_numpy(done.astype(np.int64)), extras)

    # -- the rest --------------------------------------------------------------------------------
    def reset(self) -> TensorDict:
        """Start a new episode in every env (env i with ``reset_seed(i, episodes_started[i])``)."""
        seeds = [self.reset_seed(i, int(k)) for i, k in enumerate(self.episodes_started)]
        t0 = time.perf_counter()
        obs, wrist = self._backend.reset(seeds)
        self.sim_time_s += time.perf_counter() - t0
        self._seeds[:] = seeds
        self.episodes_started += 1
        self.episode_length_buf.zero_()
        self._returns[:] = 0.0
        self._actions = [[] for _ in range(self.num_envs)]
        self._obs = self._make_obs(obs, wrist)
        return self._obs

    def state(self) -> dict:
        """Everything the envs' future depends on, as JSON data: per env the episode counter,
        the current episode's seed, steps, return and actions, plus the completed episodes not
        yet popped and the time counter. ``restore`` rebuilds the same envs from it."""
        return {"episodes_started": self.episodes_started.tolist(),
                "episode_length": self.episode_length_buf.tolist(),
                "returns": self._returns.tolist(), "seeds": self._seeds.tolist(),
                "actions": [list(map(list, acts)) for acts in self._actions],
                "completed": list(self.completed), "sim_time_s": self.sim_time_s}

    def restore(self, state: dict) -> TensorDict:
        """Return to ``state`` (of a ``TaskVecEnv`` with the same factory, envs and seeds): each
        env's in-flight episode is replayed from its seed with its actions (the suite's envs are
        deterministic given both), so the next steps are those the saved run would take."""
        n = self.num_envs
        if len(state["seeds"]) != n:
            raise ValueError(f"the saved env state has {len(state['seeds'])} envs, this "
                             f"TaskVecEnv {n}")
        if [len(a) for a in state["actions"]] != list(state["episode_length"]):
            raise ValueError("the saved env state is inconsistent: each env's actions must "
                             "number its episode length")
        t0 = time.perf_counter()
        obs, wrist = self._backend.replay(list(zip(state["seeds"], state["actions"])))
        self.episodes_started = np.asarray(state["episodes_started"], dtype=np.int64)
        self.episode_length_buf = torch.as_tensor(state["episode_length"], dtype=torch.long)
        self._returns = np.asarray(state["returns"], dtype=np.float64)
        self._seeds = np.asarray(state["seeds"], dtype=np.int64)
        self._actions = [list(map(list, acts)) for acts in state["actions"]]
        self.completed = list(state["completed"])
        self.sim_time_s = float(state["sim_time_s"]) + (time.perf_counter() - t0)
        self._obs = self._make_obs(obs, wrist)
        return self._obs

    def pop_completed(self) -> list[dict]:
        """The episodes ended since the last call (and forget them)."""
        out, self.completed = self.completed, []
        return out

    def close(self) -> None:
        self._backend.close()

    def _make_obs(self, obs: np.ndarray, wrist: np.ndarray) -> TensorDict:
        return TensorDict({"policy": torch.from_numpy(np.ascontiguousarray(obs, np.float32)),
                           "wrist": torch.from_numpy(np.ascontiguousarray(wrist, np.float32))},
                          batch_size=[self.num_envs])


def _episode_length(env: gym.Env) -> int:
    spec = getattr(env, "spec", None)
    if spec is not None and spec.max_episode_steps:
        return int(spec.max_episode_steps)
    task = getattr(env.unwrapped, "task", None)
    if task is not None:
        return int(task.max_episode_steps)
    raise ValueError(f"cannot tell the episode length of {type(env).__name__}; pass "
                     f"max_episode_length")
