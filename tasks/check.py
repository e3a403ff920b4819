"""``check_task``: gymnasium's ``check_env`` plus seeded determinism, for any registered task.

Run it on a new task and every engine before registering it (the tests run it over the whole
registry × engines). It fails loudly (``AssertionError`` naming what differed).
"""

from __future__ import annotations

import numpy as np
from gymnasium.utils.env_checker import check_env

from resbench.tasks.env import TaskEnv


def _rollout(env: TaskEnv, seed: int, n_steps: int, action_seed: int):
    """Observations (and rewards) of ``n_steps`` actions drawn from the action space with a
    seeded generator: nothing about the task's observation or action layout is assumed."""
    obs, _ = env.reset(seed=seed)
    env.action_space.seed(action_seed)
    out = [obs]
    for _ in range(n_steps):
        obs, r, term, trunc, info = env.step(env.action_space.sample())
        out.append(np.concatenate([np.ravel(obs), [r]]))
        if term or trunc:
            break
    return out


def check_task(task: str, backend: str, overrides: dict | None = None, n_steps: int = 3,
               seed: int = 123) -> None:
    """Raise ``AssertionError`` unless the task on ``backend`` is a valid, deterministic env.

    Checks: gymnasium's ``check_env`` (spaces, reset/step signatures and dtypes, seeding);
    the same seed gives bit-identical observations and rewards, also after another episode ran
    in between (the reset restores the whole engine state); a different seed gives a different
    start.
    """
    env = TaskEnv(task, backend, overrides)
    try:
        check_env(env, skip_render_check=True)
        a = _rollout(env, seed, n_steps, 0)
        _rollout(env, seed + 1, n_steps, 1)  # something else in between
        b = _rollout(env, seed, n_steps, 0)
        for k, (x, y) in enumerate(zip(a, b)):
            assert np.array_equal(x, y), (
                f"{task} on {backend}: step {k} differs between two runs from seed {seed}: "
                f"max |diff| {np.max(np.abs(x - y)):.3g}")
        other, _ = env.reset(seed=seed + 7)
        assert not np.array_equal(other, a[0]), f"{task} on {backend}: seed does not change reset"
    finally:
        env.close()
