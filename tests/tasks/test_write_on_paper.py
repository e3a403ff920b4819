"""write-on-paper: its reference stroke, its config checks, its success conditions, its teacher
(both strategies, both engines), that the marker is held by contact only."""

from __future__ import annotations

import numpy as np
import pytest

from resbench.tasks.demos.write_on_paper import _OPEN, WriteOnPaperTeacher, make_teacher
from resbench.tasks.env import TaskEnv
from resbench.tasks.sim import ENGINES
from resbench.tasks.write_on_paper import (PAPER, PEN, WriteOnPaperConfig, WriteOnPaperTask,
                                          reference_tip)



def test_reference_stroke_by_hand():
    cfg = WriteOnPaperConfig()   # a = (-0.05, 0), b = (0.05, 0), stroke from 2.8 s to 4.2 s
    p, v, ell = reference_tip(cfg, 1.0)                   # before the stroke: at a, at rest
    np.testing.assert_allclose(p, [-0.05, 0.0, 0.0])
    np.testing.assert_allclose(v, 0.0)
    assert ell == 0.0
    p, v, ell = reference_tip(cfg, 3.5)                   # τ = 1/2: σ = 1/2, σ' = 30/16 / 1.4 s
    np.testing.assert_allclose(p, [0.0, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(v, [0.1 * 30 / 16 / 1.4, 0.0, 0.0])
    assert ell == pytest.approx(0.05)
    p, v, ell = reference_tip(cfg, 2.8 + 0.25 * 1.4)      # τ = 1/4: σ = 10/64 − 15/256 + 6/1024
    sigma = 10 / 64 - 15 / 256 + 6 / 1024                 # = 0.103515625
    np.testing.assert_allclose(p, [-0.05 + 0.1 * sigma, 0.0, 0.0])
    np.testing.assert_allclose(v, [0.1 * 30 * (1 / 16) * (9 / 16) / 1.4, 0.0, 0.0])
    p, v, ell = reference_tip(cfg, 4.4)                   # after it: at b, at rest
    np.testing.assert_allclose(p, [0.05, 0.0, 0.0])
    np.testing.assert_allclose(v, 0.0)
    assert ell == pytest.approx(0.1)


@pytest.mark.parametrize("bad, match", [
    ({"stroke_times": (2.8, 5.0)}, "stroke_times"),
    ({"stroke_end": (0.2, 0.0)}, "stroke_end"),
    ({"stroke_end": (-0.05, 0.0)}, "differ"),
    ({"coverage": 1.5}, "coverage"),
    ({"pen_diameter": 0.0}, "pen_diameter"),
    ({"holder_height": 0.08}, "holder_height"),
    ({"holder_x": (0.6, 0.4)}, "holder_x"),
    ({"physics_hz": 250.0}, "multiple"),
    ({"paper_friction": -1.0}, "friction"),
])
def test_config_rejects_values_out_of_range(bad, match):
    with pytest.raises(ValueError, match=match):
        WriteOnPaperConfig(**bad)


def _episode(env, teacher, seed, strategy, touches=None):
    """One teacher episode; with a set ``touches``, also checks at every step that the engine's
    ``in_contact`` answers as ``bool(contacts)`` for the task's two touch tests, and collects
    the (pair, answer) seen."""
    env.reset(seed=seed)
    teacher.reset(env, strategy, np.random.default_rng(seed))
    pairs = ((PEN, PAPER), (env.task.robot.name, PEN))
    for step in range(env.task.max_episode_steps):
        _, _, term, trunc, info = env.step(teacher.act(env, step))
        assert info["success_possible"], (step, info)   # never "lost" in a successful episode
        if touches is not None:
            for a, b in pairs:
                touch = env.engine.in_contact(a, b)
                assert touch == bool(env.engine.contacts(a, b)), (step, a, b)
                touches.add((a, b, touch))
    assert trunc and not term
    return info


@pytest.mark.parametrize("backend", ENGINES)
def test_teacher_draws_with_both_strategies_holding_still_fails_and_the_pen_is_free(backend):
    env = TaskEnv(WriteOnPaperTask(WriteOnPaperConfig()), backend)
    try:
        teacher = make_teacher(env.task)
        assert isinstance(teacher, WriteOnPaperTeacher)
        touches: set = set()
        for seed, strategy in ((1, "front"), (2, "side")):
            info = _episode(env, teacher, seed, strategy, touches)
            assert info["success"], (strategy, info)
            assert info["max_tip_error"] <= 0.02 and info["coverage"] >= 0.9
        assert len(touches) == 4, touches     # each pair seen both touching and apart
        # do nothing: hold the start configuration; the marker stays in its holder
        obs, _ = env.reset(seed=3)
        hold = env.task.robot.rest_action(obs[:6])
        possible = []
        for _ in range(env.task.max_episode_steps):
            _, _, _, _, info = env.step(hold)
            possible.append(info["success_possible"])
        # lost at the stroke's first step (the tip is far from p_ref), and lost for good
        first = env.task.config.stroke_times[0] * env.task.config.policy_hz
        assert possible == [k < round(first) for k in range(1, len(possible) + 1)]
        assert not info["success"] and info["coverage"] == 0.0
        assert info["max_tip_error"] > 0.1 and not info["fail"]
        # no attachment: opening the hand while carrying drops the marker
        env.reset(seed=4)
        teacher.reset(env, "front", np.random.default_rng(4))
        for step in range(40):                  # grasped, lifted, carried towards the paper
            _, _, _, _, info = env.step(teacher.act(env, step))
        assert info["grasp_contact"] and env.task.pen_pose(env.engine).p[2] > 0.04
        action = teacher.act(env, 40)
        action[6:] = _OPEN
        for _ in range(15):
            env.step(action)
        assert env.task.pen_pose(env.engine).p[2] < 0.015      # it fell to the table
    finally:
        env.close()
