"""Every ResBench task as a gymnasium id, ``resbench/<task id>``, for bring-your-own-algorithm use.

>>> import gymnasium as gym
>>> import resbench                      # importing the package registers the ids
>>> env = gym.make("resbench/block-insertion-v1", backend="sapien")   # doctest: +SKIP

- One gymnasium id per task of :data:`resbench.tasks.registry`, ``resbench/<id>`` (namespace
  ``resbench``), entry point ``"resbench.tasks.env:TaskEnv"`` with ``kwargs={"task": id}``; the
  other ``TaskEnv`` arguments (``backend``, ``overrides``, ``render_mode``) are ``gym.make``
  keyword arguments. The entry point is a string, so registering imports no physics engine.
- **Aliases are not registered.** Gymnasium refuses an unversioned id next to a versioned one of
  the same name (``RegistrationError``), and it already resolves the bare name itself:
  ``gym.make("resbench/block-insertion")`` makes the highest registered version (with a
  gymnasium warning saying so), which is what :func:`resbench.tasks.aliases` means by an alias.
- **No gymnasium ``TimeLimit``** (``max_episode_steps=None`` in the spec). ``TaskEnv`` truncates
  the episode itself at the task's ``max_episode_steps``, which follows the task config
  (``overrides={"episode_seconds": 1.0}`` gives 10 steps). A ``TimeLimit`` fixed at the spec's
  default (120) would be a second, disagreeing clock: it would cut a longer configured episode
  short. ``gym.make(..., max_episode_steps=n)`` still adds one for an explicitly shorter episode.
- Importing this module (``import resbench`` does) calls :func:`register_gym_envs`; it is
  idempotent, so call it again after registering more tasks to add their ids.
"""

from __future__ import annotations

from gymnasium.envs.registration import register as gym_register
from gymnasium.envs.registration import registry as gym_registry
from gymnasium.error import RegistrationError

from resbench.tasks.registry import registry

#: Gymnasium namespace of every ResBench id.
NAMESPACE = "resbench"

#: ``"module:attr"`` of the env every id makes (imported by ``gym.make``, not here).
ENTRY_POINT = "resbench.tasks.env:TaskEnv"


def gym_id(task_id: str) -> str:
    """The gymnasium id of a task id: ``block-insertion-v1`` -> ``resbench/block-insertion-v1``."""
    return f"{NAMESPACE}/{task_id}"


def register_gym_envs() -> list[str]:
    """Register every task of :data:`resbench.tasks.registry` with gymnasium; return the ids added.

    Calling it again adds only tasks registered since (and returns ``[]`` when there are none).
    Raises ``gymnasium.error.RegistrationError`` if a ``resbench/...`` id is already registered
    with another entry point or kwargs (someone else owns that id: rename one of the two).
    """
    added = []
    for task_id in sorted(registry):
        env_id, kwargs = gym_id(task_id), {"task": task_id}
        existing = gym_registry.get(env_id)
        if existing is not None:
            if (existing.entry_point, existing.kwargs) != (ENTRY_POINT, kwargs):
                raise RegistrationError(
                    f"gymnasium id {env_id!r} is already registered with entry point "
                    f"{existing.entry_point!r} and kwargs {existing.kwargs}, expected "
                    f"{ENTRY_POINT!r} and {kwargs}; the namespace {NAMESPACE!r} is ResBench's, "
                    f"register the other env under another id")
            continue
        gym_register(id=env_id, entry_point=ENTRY_POINT, kwargs=kwargs, max_episode_steps=None)
        added.append(env_id)
    return added


# Importing this module (``import resbench`` does) registers the tasks known so far.
register_gym_envs()
