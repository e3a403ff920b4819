"""Bring your own algorithm: every task × engine through ``gym.make`` / ``gym.make_vec`` and SB3."""

import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import resbench  # noqa: F401  (registers the gym ids)
from resbench.tasks import aliases, registry
from resbench.tasks.gym_registration import ENTRY_POINT, gym_id, register_gym_envs

EPISODE_STEPS = 10
SHORTS = {  # per task: overrides that make 10-step episodes
    "block-insertion-v1": {"episode_seconds": 1.0},
    "trigger-lever-v1": {"episode_seconds": 0.5, "profile_times": [0.1, 0.2, 0.3, 0.4]},
    "write-on-paper-v1": {"episode_seconds": 0.5, "stroke_times": [0.1, 0.4]},
    "test-tube-rack-v1": {"episode_seconds": 0.5, "phase_times": [0.1, 0.2, 0.3, 0.4]},
}
SHORT = SHORTS["block-insertion-v1"]
HOLDS = {  # per task: the action that holds the start configuration, from the first observation
    "block-insertion-v1": lambda env, obs: obs[:7].copy(),     # the tip's start pose
    "trigger-lever-v1": lambda env, obs: env.unwrapped.task.robot.rest_action(obs[:6]),
    "write-on-paper-v1": lambda env, obs: env.unwrapped.task.robot.rest_action(obs[:6]),
    "test-tube-rack-v1": lambda env, obs: env.unwrapped.task.robot.rest_action(obs[:6]),
}

TASKS_ENGINES = [(t, e) for t, s in sorted(registry.items()) for e in s.engines]


@pytest.fixture(params=TASKS_ENGINES, ids=lambda p: f"{p[0]}-{p[1]}")
def made(request):
    """``gym.make`` of one registered task on one of its engines, 10-step episodes."""
    task_id, backend = request.param
    env = gym.make(gym_id(task_id), backend=backend, overrides=SHORTS[task_id])
    env.task_id = task_id
    yield env
    env.close()


def test_every_registered_task_has_short_episode_settings_here():
    assert sorted(SHORTS) == sorted(registry) == sorted(HOLDS), "add the new task to SHORTS/HOLDS"


def test_every_task_is_registered_once_and_registration_is_idempotent():
    for task_id in registry:
        spec = gym.spec(gym_id(task_id))
        assert (spec.entry_point, spec.kwargs) == (ENTRY_POINT, {"task": task_id})
        assert spec.max_episode_steps is None  # TaskEnv keeps the episode clock, see below
    assert register_gym_envs() == []  # already done by `import resbench`
    assert register_gym_envs() == []
    ours = sorted(k for k in gym.registry if k.startswith("resbench/"))
    assert ours == sorted(gym_id(t) for t in registry)


def test_unversioned_alias_makes_the_latest_version():
    # Gymnasium forbids registering `resbench/<name>` next to `resbench/<name>-v1`; it resolves
    # the bare name to the highest registered version itself (and warns that it did).
    for name, task_id in aliases().items():
        assert gym_id(name) not in gym.registry
        with pytest.warns(UserWarning, match=f"latest versioned environment `{gym_id(task_id)}`"):
            env = gym.make(gym_id(name), backend="sapien", overrides=SHORTS[task_id])
        try:
            assert env.spec.id == gym_id(task_id)
            assert env.unwrapped.task_spec.id == task_id
        finally:
            env.close()


def test_made_env_passes_gymnasium_and_sb3_checkers(made):
    with warnings.catch_warnings():
        # Design, not defects: the action is a tip pose (not in [-1, 1]); observations unbounded.
        warnings.filterwarnings("ignore", message=".*(symmetric and normalized|infinity)")
        gym_check_env(made.unwrapped, skip_render_check=True)
        sb3_check_env(made, warn=True)


def test_taskenv_alone_truncates_at_the_configured_episode_length(made):
    # No gymnasium TimeLimit: a fixed one would disagree with `episode_seconds` overrides.
    assert not any(isinstance(w, gym.wrappers.TimeLimit) for w in _wrappers(made))
    obs, _ = made.reset(seed=0)
    hold = HOLDS[made.task_id](made, obs)  # nothing fails, only the clock can end it
    for k in range(1, EPISODE_STEPS + 1):
        obs, reward, terminated, truncated, info = made.step(hold)
        assert np.all(np.isfinite(obs)) and np.isfinite(reward)
        assert not terminated
        assert truncated == (k == EPISODE_STEPS), f"step {k}: truncated={truncated}"


def test_explicit_max_episode_steps_still_cuts_shorter():
    env = gym.make(gym_id("block-insertion-v1"), backend="sapien", overrides=SHORT,
                   max_episode_steps=3)
    try:
        obs, _ = env.reset(seed=0)
        flags = [env.step(obs[:7])[3] for _ in range(3)]
        assert flags == [False, False, True]
    finally:
        env.close()


@pytest.mark.parametrize("task_id,backend", TASKS_ENGINES)
def test_make_vec_steps_two_envs_with_batched_obs(task_id, backend):
    envs = gym.make_vec(gym_id(task_id), num_envs=2, vectorization_mode="sync",
                        backend=backend, overrides=SHORTS[task_id])
    try:
        obs_dim = envs.single_observation_space.shape[0]
        obs, _ = envs.reset(seed=[0, 1])
        assert obs.shape == (2, obs_dim)
        assert not np.array_equal(obs[0], obs[1])  # two seeds, two episodes
        hold = HOLDS[task_id]
        actions = np.stack([hold(env, o) for env, o in zip(envs.envs, obs)]).astype(np.float32)
        assert actions.shape == envs.action_space.shape == (2,) + envs.single_action_space.shape
        for k in range(1, EPISODE_STEPS + 1):
            obs, reward, terminated, truncated, _ = envs.step(actions)
            assert obs.shape == (2, obs_dim) and reward.shape == (2,)
            assert np.all(np.isfinite(obs))
            assert list(truncated) == [k == EPISODE_STEPS] * 2
    finally:
        envs.close()


def test_sb3_ppo_learns_on_the_made_env(made):
    from stable_baselines3 import PPO

    model = PPO("MlpPolicy", made, n_steps=16, batch_size=16, n_epochs=1, seed=0, device="cpu")
    model.learn(32)
    assert model.num_timesteps == 32
    assert np.all(np.isfinite(model.rollout_buffer.observations))  # the last 16 steps' obs
    obs, _ = made.reset(seed=3)
    action, _ = model.predict(obs, deterministic=True)
    assert action.shape == made.action_space.shape
    assert made.action_space.contains(action.astype(made.action_space.dtype))


def test_import_registers_without_importing_an_engine():
    code = ("import sys, resbench, gymnasium as gym; "
            "assert 'resbench/block-insertion-v1' in gym.registry, sorted(gym.registry); "
            "loaded = [m for m in ('pybullet', 'sapien') if m in sys.modules]; "
            "assert not loaded, loaded")
    subprocess.run([sys.executable, "-c", code], check=True, timeout=60)


def _wrappers(env):
    while isinstance(env, gym.Wrapper):
        yield env
        env = env.env


def test_registration_adds_new_tasks_and_refuses_a_foreign_owner_of_an_id(monkeypatch):
    from gymnasium.envs.registration import EnvSpec
    from gymnasium.error import RegistrationError

    from resbench.tasks.registry import TaskSpec

    new = TaskSpec(id="fake-task-v1", entry_point="m:a", engines=("pybullet",), summary="",
                   action_summary="", observation_summary="", max_episode_steps=1)
    monkeypatch.setitem(registry, new.id, new)
    monkeypatch.setitem(gym.registry, gym_id(new.id), EnvSpec(gym_id(new.id), "other.pkg:Env"))
    with pytest.raises(RegistrationError, match="already registered with entry point 'other"):
        register_gym_envs()
    monkeypatch.delitem(gym.registry, gym_id(new.id))
    assert register_gym_envs() == [gym_id(new.id)]  # monkeypatch's undo removes it again
