"""Closed-loop checks of the Cartesian impedance controller on both engines.

The tip is commanded in free space (well above the target block), so there is no contact.
"""

import numpy as np
import pytest

from resbench.tasks.env import TaskEnv
from resbench.tasks.geometry import quat_angle

NO_FRICTION = {"viscous": [0.0] * 7, "coulomb": [0.0] * 7}
ENGINES = ["pybullet", "sapien"]


def _hold(env, pose, seconds):
    for _ in range(int(round(seconds * 10))):
        obs, *_ = env.step(pose)
    return obs


@pytest.mark.parametrize("backend", ENGINES)
def test_exact_model_reaches_and_holds_a_set_point(backend):
    # Exact model: the controller knows the block's mass, and the plant has no joint friction.
    env = TaskEnv("block-insertion", backend,
                  {"peg_modelled_mass": 0.5, "joint_friction": NO_FRICTION})
    try:
        obs, _ = env.reset(seed=5)
        goal = np.asarray(obs[:7], dtype=np.float64).copy()
        goal[:3] += [0.04, -0.03, -0.05]  # a 7 cm move
        obs = _hold(env, goal, 3.0)
        errs = []
        for _ in range(10):  # one more second, sampled at 10 Hz
            obs, *_ = env.step(goal)
            errs.append(np.linalg.norm(obs[:3] - goal[:3]))
        assert max(errs) < 1e-3, f"position error {max(errs) * 1e3:.2f} mm after settling"
        assert np.degrees(quat_angle(obs[3:7], goal[3:])) < 0.5
    finally:
        env.close()


@pytest.mark.parametrize("backend", ENGINES)
def test_closed_loop_static_stiffness_matches_k(backend):
    """The unmodelled weight of the block is a known external force: k = Δ(m g) / Δz."""
    k = 300.0
    sags = {}
    for mass in (0.5, 1.0):
        env = TaskEnv("block-insertion", backend,
                      {"peg_mass": mass, "peg_modelled_mass": 0.0, "joint_friction": NO_FRICTION,
                       "gains": {"translational_stiffness": k}})
        try:
            obs, _ = env.reset(seed=2)
            goal = np.asarray(obs[:7], dtype=np.float64).copy()
            obs = _hold(env, goal, 3.0)
            sags[mass] = goal[2] - float(obs[2])
        finally:
            env.close()
    for mass, sag in sags.items():
        assert sag == pytest.approx(mass * 9.81 / k, rel=0.10), f"{mass} kg sags {sag * 1e3:.2f} mm"
    k_measured = (1.0 - 0.5) * 9.81 / (sags[1.0] - sags[0.5])
    assert k_measured == pytest.approx(k, rel=0.10)


@pytest.mark.parametrize("backend", ENGINES)
def test_joints_at_rest_report_the_velocity_their_positions_show(backend):
    """After a move and 8 s of holding, over the last 0.5 s read at every 1 kHz step: the mean
    reported q̇ equals the mean velocity the positions show, and q̇ does not jitter about it.
    (Explicit friction gave a two-step limit cycle of ±0.0175 rad/s on joint 7, and SAPIEN's TGS
    solver a constant false 2.4e-3 rad/s on joints 4 and 6: ``results/README.md``.)"""
    env = TaskEnv("block-insertion", backend)
    try:
        obs, _ = env.reset(seed=1)
        goal = np.asarray(obs[:7], dtype=np.float64).copy()
        goal[:3] += [0.03, -0.02, -0.03]
        _hold(env, goal, 8.0)
        task, engine = env.task, env.engine
        task.apply_action(engine, goal)
        qs, qds = [], []
        for _ in range(500):
            task.control(engine)
            engine.step(1)
            q, qd = engine.get_joint_state(task.robot.name)
            qs.append(q)
            qds.append(qd)
        qs, qds = np.array(qs), np.array(qds)
        mean_reported = qds.mean(axis=0)
        from_positions = (qs[-1] - qs[0]) / ((len(qs) - 1) * task.physics_dt)
        jitter = np.sqrt(((qds - mean_reported) ** 2).mean(axis=0))
        assert np.abs(mean_reported - from_positions).max() < 2e-4, (mean_reported, from_positions)
        assert jitter.max() < 1e-3, jitter
    finally:
        env.close()


@pytest.mark.parametrize("backend", ["pybullet", "sapien"])
def test_the_bound_hot_loop_steps_exactly_like_control_then_step(backend):
    """``PandaRobot.run`` (the engine's ``torque_loop`` + the controller's ``torque_fn``)
    leaves the same joints, bit for bit, as ``control(engine); engine.step(1)``, across
    set-point changes and a reset (restore) in between."""
    from resbench.tasks.env import TaskEnv

    def rollout(fast: bool) -> np.ndarray:
        env = TaskEnv("block-insertion", backend)
        task = env.task
        if not fast:
            def slow(engine, n):
                for _ in range(n):
                    task.control(engine)
                    engine.step(1)
            task.run_substeps = slow
        out = []
        for seed in (3, 4):
            obs, _ = env.reset(seed=seed)
            rng = np.random.default_rng(seed)
            for _ in range(6):
                action = obs[:7].astype(np.float64) + np.r_[rng.normal(0, 0.01, 3), np.zeros(4)]
                obs, *_ = env.step(action)
                out.append(np.concatenate(env.engine.get_joint_state("panda")))
        env.close()
        return np.array(out)

    slow, fast = rollout(False), rollout(True)
    assert np.abs(np.diff(slow[:, :7], axis=0)).max() > 1e-4        # the arm moved
    assert np.array_equal(slow, fast)


@pytest.mark.parametrize("backend", ["pybullet", "sapien"])
def test_engine_fast_torque_loop_equals_the_generic_one(backend):
    """An engine's ``torque_loop`` override and the base class's (get_joint_state,
    set_joint_torques, step(1) per step) leave the same joints and the same held torque, bit
    for bit, for the same torque law, from a fresh env (the first step registers the
    torques) and across loops; a torque of the wrong shape is refused."""
    from resbench.tasks.sim.base import Engine

    def run(loop) -> np.ndarray:
        env = TaskEnv("block-insertion", backend)
        env.reset(seed=1)
        rng = np.random.default_rng(0)
        noise = rng.normal(0, 1.0, (50, 7))
        k = iter(range(50))

        def law(q, qd):
            return -2.0 * qd - 0.5 * (q - q0) + noise[next(k)]
        q0 = env.engine.get_joint_state("panda")[0]
        for n in (1, 9, 40):
            loop(env.engine, "panda", law, n)
        env.engine.step(3)                        # the last torque stays held
        q, qd = env.engine.get_joint_state("panda")
        assert np.abs(q - q0).max() > 1e-3                      # the law moved the arm
        out = np.concatenate([q, qd, env.engine._arts["panda"].act.tau_ff])
        with pytest.raises(ValueError, match="must have shape"):
            loop(env.engine, "panda", lambda q, qd: np.zeros(6), 2)
        env.close()
        return out

    fast = run(lambda eng, name, law, n: eng.torque_loop(name, law, n))
    generic = run(lambda eng, name, law, n: Engine.torque_loop(eng, name, law, n))
    assert np.array_equal(fast, generic)
