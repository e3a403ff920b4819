"""test-tube-rack: its reference trajectory, its config checks, its teacher (both strategies,
both engines), that doing nothing fails, that the tube is held by contact only."""

from __future__ import annotations

import math

import numpy as np
import pytest

from resbench.tasks.demos.test_tube_rack import PREGRASP, TestTubeRackTeacher
from resbench.tasks.env import TaskEnv
from resbench.tasks.sim import ENGINES
from resbench.tasks.test_tube_rack import (
    TestTubeRackConfig, TestTubeRackTask, reference_position, tilt)



def test_reference_trajectory_by_hand():
    cfg = TestTubeRackConfig()  # lift 1.2-1.8 s by 8.5 cm, carry to 2.7 s, lower to 3.4 s
    start, hole = np.array([0.4, -0.1, 0.0]), np.array([0.5, 0.1, 0.0])
    p, v = reference_position(cfg, start, hole, 0.5)                  # grasp: at rest
    np.testing.assert_allclose(p, start)
    np.testing.assert_allclose(v, 0.0)
    p, v = reference_position(cfg, start, hole, 1.5)                  # mid-lift: half, peak rate
    np.testing.assert_allclose(p, [0.4, -0.1, 0.0425])
    np.testing.assert_allclose(v, [0.0, 0.0, 0.085 * math.pi / 2 / 0.6])
    p, v = reference_position(cfg, start, hole, 1.8)                  # lifted, carry starts
    np.testing.assert_allclose(p, [0.4, -0.1, 0.085], atol=1e-12)
    np.testing.assert_allclose(v, 0.0, atol=1e-12)
    p, v = reference_position(cfg, start, hole, 2.25)                 # mid-carry
    np.testing.assert_allclose(p, [0.45, 0.0, 0.085], atol=1e-12)
    np.testing.assert_allclose(v, [0.1 * math.pi / 1.8, 0.2 * math.pi / 1.8, 0.0])
    p, v = reference_position(cfg, start, hole, 3.05)                 # mid-lowering to 3 mm
    np.testing.assert_allclose(p, [0.5, 0.1, (0.085 + 0.003) / 2])
    np.testing.assert_allclose(v, [0.0, 0.0, -0.082 * math.pi / 1.4])
    p, v = reference_position(cfg, start, hole, 3.9)                  # held in the hole
    np.testing.assert_allclose(p, [0.5, 0.1, 0.055 - 0.052])
    np.testing.assert_allclose(v, 0.0)


def test_tilt_of_a_quaternion():
    assert tilt(np.array([1.0, 0, 0, 0])) == 0.0
    half = math.radians(30) / 2
    assert tilt(np.array([math.cos(half), math.sin(half), 0, 0])) == pytest.approx(math.radians(30))


@pytest.mark.parametrize("overrides, match", [
    ({"phase_times": (1.2, 1.8, 2.7, 4.5)}, "phase_times"),
    ({"phase_times": (1.2, 1.1, 2.7, 3.4)}, "phase_times"),
    ({"insert_depth": 0.06}, "insert_depth"),
    ({"lift_height": 0.05}, "lift_height"),
    ({"hole_pitch": 0.02}, "hole_pitch"),
    ({"tube_y": (0.1, -0.1)}, "tube_y"),
    ({"tube_mass": 0.0}, "tube_mass"),
    ({"n_holes": 0}, "n_holes"),
    ({"final_tilt_deg": 30.0}, "final_tilt_deg"),
    ({"physics_hz": 250.0}, "multiple"),
])
def test_config_rejects_values_out_of_range(overrides, match):
    with pytest.raises(ValueError, match=match):
        TestTubeRackConfig(**overrides)


@pytest.fixture(params=ENGINES)
def env(request):
    env = TaskEnv(TestTubeRackTask(TestTubeRackConfig()), request.param)
    yield env
    env.close()


def _run_teacher(env, teacher, seed, strategy, steps=None):
    env.reset(seed=seed)
    teacher.reset(env, strategy, np.random.default_rng(seed))
    info, possible = {}, []
    for step in range(env.task.max_episode_steps if steps is None else steps):
        _, _, term, trunc, info = env.step(teacher.act(env, step))
        possible.append(info["success_possible"])
    return term, trunc, {**info, "possible_at_every_step": all(possible)}


def test_teacher_succeeds_with_both_strategies_and_holding_still_fails(env):
    teacher = TestTubeRackTeacher(env.task)
    for seed, strategy in ((1, "side"), (2, "above")):
        term, trunc, info = _run_teacher(env, teacher, seed, strategy)
        assert trunc and not term
        assert info["success"], (env.backend, strategy, info)
        assert info["possible_at_every_step"]   # never "lost" in a successful episode
        assert info["in_hole"] and info["tilt_deg"] <= 10 and info["max_position_error"] <= 0.03
    obs, _ = env.reset(seed=3)
    hold = env.task.robot.rest_action(obs[:6])
    possible = []
    for _ in range(env.task.max_episode_steps):
        _, _, _, _, info = env.step(hold)
        possible.append(info["success_possible"])
    lost = possible.index(False)                # the reference lifted away from the tube
    assert possible[:lost] == [True] * lost and not any(possible[lost:])
    assert not info["success"] and not info["in_hole"]
    assert abs(info["lift"]) < 0.005                          # the tube never moved
    assert info["max_position_error"] > 0.1                    # while its reference went away


def test_teacher_episodes_do_not_depend_on_the_one_before(env):
    """The reset's contact-cache steps make an episode independent of what ran before."""
    teacher = TestTubeRackTeacher(env.task)
    finals = []
    for seed in (5, 6, 5):
        _run_teacher(env, teacher, seed, "above", steps=30)   # through the grasp and lift start
        finals.append(env.task.observe(env.engine, 30))
    np.testing.assert_array_equal(finals[0], finals[2])


def test_the_tube_is_held_by_contact_only(env):
    """Lift the tube with the teacher, then open the hand where it is: the tube falls."""
    teacher = TestTubeRackTeacher(env.task)
    lifted_at = int(round(env.task.config.phase_times[1] * env.task.config.policy_hz))
    _, _, info = _run_teacher(env, teacher, 4, "side", steps=lifted_at)
    lifted = info["lift"]
    assert lifted > 0.06 and info["contact"]                   # up in the hand
    action = teacher.act(env, lifted_at)
    action[6:] = PREGRASP                                      # same wrist, fingers open
    for _ in range(20):                                        # 1 s: it may bounce first
        _, _, _, _, info = env.step(action)
    assert info["lift"] < lifted - 0.04 and not info["contact"]  # it fell out of the hand
