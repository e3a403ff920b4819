"""The speed script's like-for-like reference (``scripts/bench_env_speed.py``): replaying the
torques the env's 1 kHz controller sent, by the engine's own calls, steps the scene along the
env's own trajectory, so the env / replay ratio compares the same physics."""

from __future__ import annotations

import numpy as np
import pytest

from resbench.tasks.env import TaskEnv
from resbench.tasks.sim import ENGINES


@pytest.mark.parametrize("backend", ENGINES)
def test_replay_follows_the_env_trajectory(backend, script):
    bench = script("bench_env_speed")
    env = TaskEnv("block-insertion", backend)
    try:
        actions = bench.episode_actions(env, "demo", 5)
        assert not np.allclose(actions[0], actions[-1])      # the demo moves the set-point
        sent = bench.record_torques(env, lambda: [env.step(a) for a in actions])
        assert len(sent) == 5 * env.task.control_substeps
        name = env.task.robot.name
        q_env, qd_env = env.engine.get_joint_state(name)
        replay = bench.replay_loop(env, sent)
        env.reset(seed=0)
        replay()
        q, qd = env.engine.get_joint_state(name)
        np.testing.assert_array_equal(q, q_env)
        np.testing.assert_array_equal(qd, qd_env)
        # reading the state each step (the replay_read reference) leaves the physics as it is
        env.reset(seed=0)
        bench.replay_loop(env, sent, read=True)()
        q, qd = env.engine.get_joint_state(name)
        np.testing.assert_array_equal(q, q_env)
        np.testing.assert_array_equal(qd, qd_env)
        # and the held torque, the older reference, does not follow it (the arm falls)
        env.reset(seed=0)
        env.task.control(env.engine)
        env.engine.step(len(sent))
        assert np.abs(env.engine.get_joint_state(name)[0] - q_env).max() > 1e-3
    finally:
        env.close()
