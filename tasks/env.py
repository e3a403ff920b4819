"""The generic gymnasium env that runs every task the same way (see ``resbench.tasks.base``)."""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np

from resbench.tasks.registry import TaskSpec, resolve
from resbench.tasks.base import Task
from resbench.core.config import apply_overrides
from resbench.tasks.sim import ENGINES, make_engine


def make_task_config(task_id: str, overrides: dict | None = None) -> tuple[TaskSpec, Any]:
    """Resolve ``task_id`` (id or alias) and its config: the task class's defaults, the spec's
    config, then ``overrides``. No task is built (its ``episode_steps`` is the episode length)."""
    spec = resolve(task_id)
    cfg = apply_overrides(spec.load_class().config_class(), spec.config, f"{spec.id} spec config")
    return spec, apply_overrides(cfg, overrides, "task")


def make_task(task_id: str, overrides: dict | None = None) -> tuple[TaskSpec, Task]:
    """Resolve ``task_id`` (id or alias) and build its task with the spec's config + overrides."""
    spec, cfg = make_task_config(task_id, overrides)
    return spec, spec.load_class()(cfg)


@dataclass(frozen=True)
class EnvSpec:
    """A ``TaskEnv`` described as data: the task class's entry point (``"module:Class"``), its
    full task config (the ``to_dict`` form) and the engine. Calling it builds the env, so it is
    an env factory; ``to_json`` / ``from_json`` carry it to a worker process as text instead of
    pickled code (``resbench.baselines.envs.batch``)."""

    entry_point: str
    config: dict
    backend: str

    def __call__(self) -> "TaskEnv":
        from resbench.core.entry_points import load_entry_point
        cls = load_entry_point(self.entry_point)
        cfg = apply_overrides(cls.config_class(), self.config,
                              f"{self.entry_point} env spec config")
        return TaskEnv(cls(cfg), self.backend)

    def to_json(self) -> str:
        return json.dumps({"entry_point": self.entry_point, "config": self.config,
                           "backend": self.backend}, sort_keys=True)

    @classmethod
    def from_json(cls, text: str) -> "EnvSpec":
        d = json.loads(text)
        if not isinstance(d, dict) or set(d) != {"entry_point", "config", "backend"} \
                or not isinstance(d["config"], dict):
            raise ValueError(f"an env spec is a JSON object with entry_point, config (an "
                             f"object) and backend; got {text[:200]!r}")
        return cls(str(d["entry_point"]), d["config"], str(d["backend"]))


class TaskEnv(gym.Env):
    """A registered task on a named physics engine, as a gymnasium env.

    Args:
        task: task id or alias (``block-insertion``) — or a ready ``Task`` instance.
        backend: engine name, ``pybullet`` or ``sapien``.
        overrides: task-config overrides (unknown keys are an error).
        render_mode: ``None`` or ``"rgb_array"``.

    The engine is built once; ``reset`` restores the post-build snapshot and then draws the
    episode from the seeded generator, so the same seed gives the same episode whatever ran
    before.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, task: str | Task = "block-insertion", backend: str = "pybullet",
                 overrides: dict | None = None, render_mode: str | None = None):
        if isinstance(task, Task):
            if overrides:
                raise ValueError("overrides apply to a task id, not to a ready Task instance")
            self.task_spec, self.task = None, task
        else:
            self.task_spec, self.task = make_task(task, overrides)
            if backend not in self.task_spec.engines and backend in ENGINES:
                raise ValueError(f"task {self.task_spec.id} does not support engine {backend!r}; "
                                 f"it supports {', '.join(self.task_spec.engines)}")
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode {render_mode!r} is not supported; use 'rgb_array'")
        self.render_mode = render_mode
        self.backend = backend
        self.engine = make_engine(backend, dt=self.task.physics_dt, render=render_mode is not None,
                                  solver=self.task.physics_solver,
                                  solver_iterations=self.task.solver_iterations_for(backend))
        self.task.build(self.engine)
        self._snapshot = self.engine.snapshot()
        self.observation_space = self.task.observation_space
        self.action_space = self.task.action_space
        self._step = 0
        self._substeps = self.task.control_substeps

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self.engine.restore(self._snapshot)
        self.task.initialize_episode(self.engine, self.np_random)
        self._step = 0
        info = self.task.evaluate(self.engine, 0)
        return self.task.observe(self.engine, 0), info

    def step(self, action):
        action = np.asarray(action, dtype=np.float64)
        if action.shape != self.action_space.shape:
            raise ValueError(f"action has shape {action.shape}, expected {self.action_space.shape}")
        if not np.all(np.isfinite(action)):
            raise ValueError(f"action contains NaN or inf: {action}")
        task, engine = self.task, self.engine
        task.apply_action(engine, action)
        task.run_substeps(engine, self._substeps)
        self._step += 1
        info = task.evaluate(engine, self._step)
        reward = float(task.reward(engine, info))
        obs = task.observe(engine, self._step)
        terminated = bool(info["fail"])
        truncated = self._step >= task.max_episode_steps
        return obs, reward, terminated, truncated, info

    def render(self) -> np.ndarray | None:
        if self.render_mode is None:
            return None
        cams = self.task.cameras()
        if not cams:
            raise RuntimeError(f"{type(self.task).__name__} defines no camera")
        camera = next(iter(cams.values()))
        focus = self.task.camera_focus(self.engine)
        return self.engine.render(camera.framing(focus) if len(focus) else camera)

    def close(self) -> None:
        self.engine.close()

    @property
    def hold_obs_indices(self) -> tuple[int, ...] | None:
        """The task's ``hold_obs_indices`` (``resbench.tasks.base.Task``)."""
        return self.task.hold_obs_indices

    @property
    def episode_step(self) -> int:
        return self._step

    def describe(self) -> dict[str, Any]:
        """Engine name/version for result records."""
        return {"name": self.backend, "version": self.engine.version}
