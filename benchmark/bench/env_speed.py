"""Simulated seconds per wall-clock second: the full env vs raw engine stepping, per engine.

For each engine, in one run, from the reset of seed 0, along ``--motion`` (``demo``: the task's
scripted demonstration, approach and insertion into the hole, one whole 12 s episode by default;
``hold``: the start pose held, the arm standing):
- ``env``: ``TaskEnv("block-insertion")`` stepping the motion's set-points (Cartesian impedance
  at 1 kHz + physics, observation/reward at 10 Hz) — the cost a method pays;
- ``replay``: the same scene stepped by the engine's own calls only (PhysX ``set_qf`` + step,
  PyBullet ``setJointMotorControlArray`` + ``stepSimulation``), sending the torques the env's
  controller sent, recorded in an untimed pass: the env's own trajectory (checked: the same
  joint positions at the end), so the same contacts and solver work, without the controller,
  the state reads or the task code — the like-for-like reference;
- ``replay_read``: the replay, reading the joint state each step with the call the env's loop
  uses (SAPIEN ``get_qpos`` + ``get_qvel``, PyBullet ``getJointStates``), the result unused: the
  least engine I/O any feedback torque loop makes through the engine's Python API, so env /
  replay_read is what the controller's law and the task's code cost beyond it;
- ``raw``: the same scene stepped with ``engine.step()`` only, the controller's first torque
  held constant by the engine (this benchmark's reference before ``replay``). Without feedback the
  arm falls within about 2 s and lies on the ground, a different scene state whose physics
  costs more (PyBullet ≈ 43 against ≈ 23 µs a step), so ``ratio`` flatters the env over long
  blocks; kept to compare with the earlier tables;
- ``ratio_replay`` = env / replay speed (the target ≥ 0.80), ``ratio_replay_read`` = env /
  replay_read, ``ratio`` = env / raw: each the
  median over ``--repeats`` rounds of the ratio of blocks timed back to back (``bench_env``);
and ManiSkill3's CPU ``PegInsertionSide-v1`` (its own physics rate) for reference.

    benchmark bench env-speed [--motion demo|hold] [--seconds 12] [--repeats 5]
                              [--engines pybullet sapien] [--no-maniskill]
                              [--breakdown] [--json FILE]
"""

from __future__ import annotations

import time

import numpy as np


def record_torques(env, run) -> list:
    """The torques the robot's 1 kHz loop sends to the engine while ``run()`` steps ``env``
    (untimed): float32 arrays on SAPIEN (what its loop sends), float64 on PyBullet."""
    robot = env.task.robot
    torque, sent = robot._torque, []
    out = getattr(torque, "float32_out", None)
    sends_float32 = out is not None and env.engine.name == "sapien"

    def recording(q, qd):
        tau = torque(q, qd)
        sent.append(out.copy() if sends_float32 else tau.copy())
        return tau
    if out is not None:
        recording.float32_out = out
    robot._torque = recording
    try:
        env.reset(seed=0)
        run()
    finally:
        robot._torque = torque
    return sent


def replay_loop(env, sent: list, read: bool = False):
    """``replay()``: one engine step per torque in ``sent``, by the engine's own calls only;
    with ``read`` each step also reads the joint state with the call the env's loop uses
    (``Engine.raw_torque_replay``)."""
    return env.engine.raw_torque_replay(env.task.robot.name, sent, read)


def episode_actions(env, motion: str, n: int) -> list:
    """``n`` set-points from the reset of seed 0: ``hold`` (the start pose, the arm stands) or
    ``demo`` (the task's scripted demonstration of seed 0, approach and insertion into the
    hole: the motion and contacts of a real episode)."""
    obs, _ = env.reset(seed=0)
    if motion == "hold":
        return [np.asarray(obs[:7], dtype=np.float64)] * n
    from resbench.tasks.demos.block_insertion import demonstrate
    poses = demonstrate(env.task.config, np.random.default_rng(0))[1:]
    return [np.asarray(poses[min(k, len(poses) - 1)], dtype=np.float64) for k in range(n)]


def breakdown(backend: str, steps: int = 20_000, decisions: int = 2_000) -> dict:
    """Where the env's time goes beyond the replay's (µs): each call of the 1 kHz loop timed by
    ``perf_counter`` inside the loop (as the engine's ``torque_loop`` makes them, after a physics
    step: ``state`` the joint read, ``to_arrays`` PyBullet's tuples to arrays, ``law`` the
    controller's compiled torque, ``send`` the torque to the engine, ``step`` the physics; the
    timer adds ≈ 0.1 µs a call), and the 10 Hz work of one policy step (``apply_action``,
    ``evaluate``, ``reward``, ``observe``; called back to back, so warmer than in an episode)."""
    from resbench.tasks.env import TaskEnv
    env = TaskEnv("block-insertion", backend)
    obs, _ = env.reset(seed=0)
    hold = np.asarray(obs[:7], dtype=np.float64)
    for _ in range(3):
        env.step(hold)
    task, engine, robot = env.task, env.engine, env.task.robot
    law, clock = robot._torque, time.perf_counter
    parts = engine.time_torque_loop(robot.name, law, steps)
    env.reset(seed=0)
    info = task.evaluate(engine, 1)
    for name, fn in (("apply_action", lambda: task.apply_action(engine, hold)),
                     ("evaluate", lambda: task.evaluate(engine, 1)),
                     ("reward", lambda: task.reward(engine, info)),
                     ("observe", lambda: task.observe(engine, 1))):
        t0 = clock()
        for _ in range(decisions):
            fn()
        parts[f"policy_step.{name}"] = 1e6 * (clock() - t0) / decisions
    env.close()
    return {"engine": backend, "us": parts}


def bench_env(backend: str, seconds: float, repeats: int, motion: str = "demo") -> dict:
    """``repeats`` rounds, each an env, a raw and a replay block of ``seconds`` simulated
    seconds from the same reset, back to back (their order reversed every other round), so the
    timings of a round see the same machine speed. The ratios reported are the **medians of the
    rounds' paired ratios**; ``ratio_best`` (best raw / best env over all rounds) and the ranges
    of the paired ratios are kept beside them. On a machine whose speed drifts by tens of percent
    within a minute (measured here), a ratio of best times taken seconds apart reads that
    drift as env overhead; a paired ratio does not."""
    from resbench.tasks.env import TaskEnv
    env = TaskEnv("block-insertion", backend)
    n = max(1, int(round(seconds * 10)))
    actions = episode_actions(env, motion, n)
    steps = n * env.task.control_substeps
    sim_time = steps * env.task.physics_dt

    def time_env() -> float:
        env.reset(seed=0)
        t = time.perf_counter()
        for a in actions:
            env.step(a)
        return time.perf_counter() - t

    def time_raw() -> float:
        env.reset(seed=0)
        # Same scene, same start: the controller's torque of the first step is computed once and
        # held by the engine (its zero-order hold); the arm then falls (module docstring).
        env.task.control(env.engine)
        step = env.engine.step
        t = time.perf_counter()
        for _ in range(steps):
            step(1)
        return time.perf_counter() - t

    sent = record_torques(env, lambda: [env.step(a) for a in actions])
    if len(sent) != steps:
        raise RuntimeError(f"recorded {len(sent)} torques for {steps} physics steps")
    name = env.task.robot.name
    end_env = np.concatenate(env.engine.get_joint_state(name))
    replay = replay_loop(env, sent)
    env.reset(seed=0)
    replay()
    # the replay's end state against the env's (joint positions and velocities): 0 = the same
    drift = float(np.abs(np.concatenate(env.engine.get_joint_state(name)) - end_env).max())

    replay_read = replay_loop(env, sent, read=True)

    def timer(fn):
        def timed() -> float:
            env.reset(seed=0)
            t = time.perf_counter()
            fn()
            return time.perf_counter() - t
        return timed
    time_replay, time_replay_read = timer(replay), timer(replay_read)

    for fn in (time_env, time_raw, time_replay, time_replay_read):
        fn()  # warm-up (compiled kernels, caches), not counted
    envs, raws, replays, replays_read = [], [], [], []
    for r in range(repeats):
        order = [(envs, time_env), (raws, time_raw), (replays, time_replay),
                 (replays_read, time_replay_read)]
        for out, fn in (order if r % 2 == 0 else order[::-1]):
            out.append(fn())
    env.close()
    paired = np.array(raws) / np.array(envs)
    paired_replay = np.array(replays) / np.array(envs)
    paired_read = np.array(replays_read) / np.array(envs)
    best_env, best_raw = min(envs), min(raws)
    return {"engine": backend, "motion": motion, "sim_s": sim_time, "rounds": repeats,
            "ratio_replay": float(np.median(paired_replay)),
            "replay_max_joint_state_difference": drift,
            "ratio_replay_min": float(paired_replay.min()),
            "ratio_replay_max": float(paired_replay.max()),
            "replay_us_per_physics_step": 1e6 * min(replays) / steps,
            "ratio_replay_read": float(np.median(paired_read)),
            "ratio_replay_read_min": float(paired_read.min()),
            "ratio_replay_read_max": float(paired_read.max()),
            "replay_read_us_per_physics_step": 1e6 * min(replays_read) / steps,
            "env_sim_per_wall": sim_time / best_env, "raw_sim_per_wall": sim_time / best_raw,
            "ratio": float(np.median(paired)), "ratio_best": best_raw / best_env,
            "ratio_min": float(paired.min()), "ratio_max": float(paired.max()),
            "env_us_per_physics_step": 1e6 * best_env / steps,
            "raw_us_per_physics_step": 1e6 * best_raw / steps}


def bench_maniskill(seconds: float) -> dict:
    """ManiSkill3's PegInsertionSide-v1 stepped with zero actions for ``seconds`` of simulated
    time (``resbench.tasks.sim.maniskill_reference``: ManiSkill runs on SAPIEN, so it is imported
    behind the engine boundary)."""
    from resbench.tasks.sim.maniskill_reference import time_peg_insertion
    return time_peg_insertion(seconds)


def table(rows: list[dict], motion: str, seconds: float, repeats: int) -> list[str]:
    """The printed table of ``bench_env`` / ``bench_maniskill`` rows (an error row: its
    message)."""
    lines = [f"motion {motion}, {seconds:g} simulated s per block, {repeats} rounds",
             "| engine | env sim-s / wall-s | raw sim-s / wall-s | env / raw, paired median "
             "[range] | best env / best raw | env / replay, paired median [range] | env µs/step "
             "| raw µs/step | replay µs/step | env / replay with the state read, paired median "
             "[range] | replay with the read µs/step |",
             "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        if "error" in r:
            lines.append(f"| {r['engine']} | error: {r['error']} | | | | | | | | | |")
        elif "raw_sim_per_wall" in r:
            lines.append(
                f"| {r['engine']} | {r['env_sim_per_wall']:.2f} | {r['raw_sim_per_wall']:.2f} | "
                f"{100 * r['ratio']:.0f}% [{100 * r['ratio_min']:.0f}, "
                f"{100 * r['ratio_max']:.0f}] | "
                f"{100 * r['ratio_best']:.0f}% | {100 * r['ratio_replay']:.0f}% "
                f"[{100 * r['ratio_replay_min']:.0f}, {100 * r['ratio_replay_max']:.0f}] | "
                f"{r['env_us_per_physics_step']:.0f} | {r['raw_us_per_physics_step']:.0f} | "
                f"{r['replay_us_per_physics_step']:.0f} | {100 * r['ratio_replay_read']:.0f}% "
                f"[{100 * r['ratio_replay_read_min']:.0f}, "
                f"{100 * r['ratio_replay_read_max']:.0f}] | "
                f"{r['replay_read_us_per_physics_step']:.0f} |")
        else:
            lines.append(
                f"| {r['engine']} ({r['sim_freq']} Hz physics, {r['control_freq']} Hz control) "
                f"| {r['env_sim_per_wall']:.2f} | | | | | | | | | |")
    return lines


def breakdown_line(b: dict) -> str:
    """One ``breakdown`` result as a line: the 1 kHz loop's calls, then the 10 Hz work."""
    loop = {k: v for k, v in b["us"].items() if not k.startswith("policy_step.")}
    tenhz = {k[len("policy_step."):]: v for k, v in b["us"].items()
             if k.startswith("policy_step.")}
    return (f"{b['engine']}, µs per 1 kHz step: "
            + ", ".join(f"{k} {v:.1f}" for k, v in loop.items())
            + "; per policy step (10 Hz): " + ", ".join(f"{k} {v:.0f}" for k, v in tenhz.items())
            + f" (total {sum(tenhz.values()):.0f})")
