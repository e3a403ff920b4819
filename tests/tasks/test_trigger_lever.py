"""trigger-lever: its reference profile, its success conditions, its teacher; the hand
controller's mimic coupling on both engines."""

from __future__ import annotations

import math

import numpy as np
import pytest

from resbench.tasks.robots.hand import HandRobot
from resbench.tasks.demos.trigger_lever import TriggerLeverTeacher
from resbench.tasks.env import TaskEnv
from resbench.tasks.sim import ENGINES, make_engine
from resbench.tasks.trigger_lever import TriggerLeverConfig, TriggerLeverTask, reference_angle


def test_reference_profile_by_hand():
    cfg = TriggerLeverConfig()  # rise 1.0 -> 1.8 s to 0.5 rad, hold to 2.2 s, back by 2.8 s
    assert reference_angle(cfg, 0.5) == (0.0, 0.0)
    theta, rate = reference_angle(cfg, 1.4)        # mid-rise: A/2, peak rate A π / (2 · 0.8)
    assert theta == pytest.approx(0.25) and rate == pytest.approx(0.5 * math.pi / 1.6)
    assert reference_angle(cfg, 2.0) == (0.5, 0.0)
    theta, rate = reference_angle(cfg, 2.5)        # mid-return
    assert theta == pytest.approx(0.25) and rate == pytest.approx(-0.5 * math.pi / 1.2)
    assert reference_angle(cfg, 2.9) == (0.0, 0.0)


def test_config_rejects_a_profile_outside_the_episode():
    with pytest.raises(ValueError, match="profile_times"):
        TriggerLeverConfig(profile_times=(1.0, 1.8, 2.2, 3.5))


@pytest.mark.parametrize("backend", ENGINES)
def test_teacher_succeeds_with_both_strategies_and_holding_still_fails(backend):
    env = TaskEnv(TriggerLeverTask(TriggerLeverConfig()), backend)
    try:
        teacher = TriggerLeverTeacher(env.task)
        for seed, strategy in ((1, "palm"), (2, "fingertips")):
            env.reset(seed=seed)
            teacher.reset(env, strategy, np.random.default_rng(seed))
            for step in range(env.task.max_episode_steps):
                _, _, term, trunc, info = env.step(teacher.act(env, step))
                assert info["success_possible"], (strategy, step, info)
            assert trunc and not term
            assert info["success"], (strategy, info)
            assert info["max_angle"] >= 0.42 and abs(info["angle"]) <= 0.05
        obs, _ = env.reset(seed=3)
        hold = env.task.robot.rest_action(obs[:6])
        possible = []
        for _ in range(env.task.max_episode_steps):
            _, _, _, _, info = env.step(hold)
            possible.append(info["success_possible"])
        lost = possible.index(False)            # the reference left the lever behind
        assert possible[:lost] == [True] * lost and not any(possible[lost:])
        assert not info["success"] and info["max_angle"] < 0.05   # the lever never moved
        assert info["max_angle_error"] == pytest.approx(0.5, abs=0.02)
    finally:
        env.close()


@pytest.mark.parametrize("backend", ENGINES)
def test_inspire_followers_track_their_leaders_through_the_drives(backend):
    """PyBullet has no mimic joints and SAPIEN's are not built: the controller couples them,
    and each follower's drive brings it to ``m q_leader + o`` on both engines."""
    robot = HandRobot("inspire")
    with make_engine(backend, dt=1 / 240) as engine:
        robot.build(engine)
        low, high = robot.action_limits()
        action = np.concatenate([[0.0, 0.0, 0.3, 0.0, 0.0, 0.0], 0.5 * (low[6:] + high[6:])])
        robot.reset(engine, action[:6])
        robot.apply(engine, action)
        engine.step(240)
        q = engine.get_joint_state(robot.name)[0]
    names = robot.joint_names
    for follower, leader, mult, off in robot.spec.mimic:
        qf, ql = q[names.index(follower)], q[names.index(leader)]
        assert qf == pytest.approx(mult * ql + off, abs=0.03), (follower, qf, ql)
    leaders = [names.index(j) for j in robot.spec.finger_joints]
    np.testing.assert_allclose(q[leaders], action[6:], atol=0.03)


def test_slerp_and_smoothstep_by_hand():
    from resbench.tasks.demos.teacher import smoothstep
    from resbench.tasks.geometry import quat_slerp, yaw_quat

    np.testing.assert_allclose(quat_slerp(yaw_quat(0.0), yaw_quat(math.pi / 2), 0.5),
                               yaw_quat(math.pi / 4), atol=1e-12)
    # the shorter arc: -q is the same rotation as q
    np.testing.assert_allclose(quat_slerp(yaw_quat(0.0), -yaw_quat(0.4), 0.25),
                               yaw_quat(0.1), atol=1e-12)
    assert [smoothstep(s) for s in (-1.0, 0.0, 0.5, 1.0, 2.0)] == [0.0, 0.0, 0.5, 1.0, 1.0]


def test_the_teacher_refuses_another_hand():
    with pytest.raises(ValueError, match="written for the Allegro hand, not 'inspire'"):
        TriggerLeverTeacher(TriggerLeverTask(TriggerLeverConfig(hand="inspire")))
