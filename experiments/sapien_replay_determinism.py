"""SAPIEN same-seed replay after other episodes (issue: ``check_task`` on the hand tasks).

    python experiments/sapien_replay_determinism.py [TASK ...] [--steps 3] [--order 0,0,1,0,2,0]
        [--same-physx-scene] [--time EPISODES]

Runs random-action episodes (``check_task``'s rollout: seeded reset, seeded action samples)
in the order of ``--order`` on one env and prints, for every replay of a seed, the largest
difference to that seed's first episode (0.0 = bit-identical). ``--same-physx-scene`` patches
the engine back to what it did before the fix (``restore`` unpacks the state into the same PhysX
scene) and then also prints the first physics step at which the replay's state differs and the
contacts of that step: their geometry (points, normals, separations) is bit-identical while the
solved forces differ, i.e. the PhysX solver saw the same contacts from the same state and
solved them differently (most likely in a different constraint order, which depends on the
scene's history). The script reads the SAPIEN engine's private body table for the names of
the bodies whose contacts it lists. ``--time N`` reports the
reset time and the time of N full random-action episodes, to weigh the fix's cost.

Findings and the fix: ``tasks/sim/sapien_engine.py`` (module docstring, "Fresh PhysX scene").
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import resbench.tasks.sim.sapien_engine as se
from resbench.tasks.env import TaskEnv

SEED = 123


def rollout(env: TaskEnv, offset: int, steps: int, physics: bool = False):
    """Observations and rewards of ``steps`` random actions from reset seed ``SEED + offset``
    and action seed ``offset`` (as ``check_task``); with ``physics``, also the state and the
    contacts after every physics step."""
    obs, _ = env.reset(seed=SEED + offset)
    env.action_space.seed(offset)
    out, states, contacts = [np.ravel(obs)], [], []
    task, engine = env.task, env.engine
    hand = task.robot.name
    others = list(engine._bodies)
    for _ in range(steps):
        action = env.action_space.sample()
        if not physics:
            obs, r, *_ = env.step(action)
            out.append(np.concatenate([np.ravel(obs), [r]]))
            continue
        task.apply_action(engine, np.asarray(action, dtype=np.float64))
        for _ in range(task.control_substeps):
            task.control(engine)
            engine.step(1)
            q, qd = engine.get_joint_state(hand)
            poses = [engine.get_body_pose(n).to_array() for n in others]
            states.append(np.concatenate([q, qd, *poses]))
            contacts.append({(hand, n): engine.contacts(hand, n) for n in others}
                            | {(a, b): engine.contacts(a, b) for i, a in enumerate(others)
                               for b in others[i + 1:] if not (engine._bodies[a].static
                                                                and engine._bodies[b].static)})
    return out, states, contacts


def max_diff(a, b) -> float:
    return max(float(np.max(np.abs(x - y))) for x, y in zip(a, b))


def first_divergence(task: str, steps: int) -> None:
    """On a new env: seed offset 0, then 1, then 0 again (``check_task``'s order, without its
    ``check_env`` episodes), physics step by step."""
    env = TaskEnv(task, "sapien")
    _, sa, ca = rollout(env, 0, steps, physics=True)
    rollout(env, 1, steps, physics=True)
    _, sb, cb = rollout(env, 0, steps, physics=True)
    env.close()
    k = next((i for i, (x, y) in enumerate(zip(sa, sb)) if not np.array_equal(x, y)), None)
    if k is None:
        print("  physics states identical at every step")
        return
    print(f"  first physics step whose resulting state differs: {k} (max |diff| "
          f"{np.max(np.abs(sa[k] - sb[k])):.3g}); its contacts:")
    for pair, pts in ca[k].items():
        other_pts = cb[k][pair]
        if not pts and not other_pts:
            continue
        geo = len(pts) == len(other_pts) and all(
            np.array_equal(p.point, o.point) and np.array_equal(p.normal, o.normal)
            and p.separation == o.separation for p, o in zip(pts, other_pts))
        fa = np.array([p.normal_force for p in pts])
        fb = np.array([p.normal_force for p in other_pts])
        forces = "same forces" if geo and np.array_equal(fa, fb) else \
            f"forces {np.round(fa, 3).tolist()} vs {np.round(fb, 3).tolist()}"
        print(f"    {pair}: {len(pts)} points, geometry {'identical' if geo else 'differs'}, "
              f"{forces}")


def time_episodes(env: TaskEnv, episodes: int) -> None:
    resets, total, steps = [], 0.0, 0
    for ep in range(episodes):
        t0 = time.perf_counter()
        env.reset(seed=ep)
        resets.append(time.perf_counter() - t0)
        env.action_space.seed(ep)
        done = False
        while not done:
            _, _, term, trunc, _ = env.step(env.action_space.sample())
            steps += 1
            done = term or trunc
        total += time.perf_counter() - t0
    print(f"  {episodes} episodes: reset {1e3 * np.median(resets):.2f} ms (median), "
          f"{steps / total:.1f} env steps/s including resets")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("tasks", nargs="*", default=["write-on-paper-v1", "test-tube-rack-v1"])
    ap.add_argument("--steps", type=int, default=3)
    ap.add_argument("--order", default="0,0,1,0,2,0",
                    help="seed offsets (from 123) of the episodes, run in this order")
    ap.add_argument("--same-physx-scene", action="store_true",
                    help="restore into the same PhysX scene (the behaviour before the fix)")
    ap.add_argument("--time", type=int, default=0, metavar="EPISODES")
    args = ap.parse_args()
    if args.same_physx_scene:
        se.SapienEngine._fresh_physx_scene = lambda self: None
    order = [int(s) for s in args.order.split(",")]
    for task in args.tasks:
        env = TaskEnv(task, "sapien")
        first: dict[int, list] = {}
        print(task)
        for s in order:
            out, _, _ = rollout(env, s, args.steps)
            if s in first:
                print(f"  seed {SEED + s} replay: max |diff| {max_diff(first[s], out):.3g}")
            else:
                first[s] = out
        if args.same_physx_scene:
            first_divergence(task, args.steps)
        if args.time:
            time_episodes(env, args.time)
        env.close()


if __name__ == "__main__":
    main()
