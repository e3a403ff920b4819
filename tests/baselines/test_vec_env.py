"""``TaskVecEnv``: the same trajectories as single envs from the same seeds, in one process and
over worker processes, with rsl_rl's step contract (auto-reset, dones, time_outs, groups)."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from toy_envs import make_toy_reach  # noqa: E402  (torch-free: quick worker start-up)

from resbench.baselines.envs.batch import split_envs, task_wrist  # noqa: E402
from resbench.baselines.envs.rsl_vec_env import TaskVecEnv  # noqa: E402

N, STEPS, T = 3, 45, 8          # 45 steps of 8-step episodes: several auto-resets per env
make_env = make_toy_reach(T, "pybullet")   # PyBullet builds it in ms (SAPIEN ~2 s per process)


def reset_seed(i: int, k: int) -> int:
    return 1000 * i + k


def controller(obs: np.ndarray) -> np.ndarray:
    """A deterministic feedback law on (q, q*): the actions depend on each env's own state."""
    q, goal = obs[..., :2], obs[..., 2:]
    return q + 0.3 * (goal - q)


def single_env_reference():
    """Per env: (obs before each step, wrist, reward, done, time_out) from a lone TaskEnv."""
    out = []
    for i in range(N):
        env = make_env()
        k = 0
        obs, _ = env.reset(seed=reset_seed(i, k))
        rows = []
        for _ in range(STEPS):
            o, r, te, tr, _ = env.step(controller(obs))
            if te or tr:
                k += 1
                o, _ = env.reset(seed=reset_seed(i, k))
            rows.append((np.asarray(o, np.float32), task_wrist(env).astype(np.float32), r,
                         te or tr, tr and not te))
            obs = o
        env.close()
        out.append(rows)
    return out


@pytest.fixture(scope="module")
def reference():
    return single_env_reference()


def run_vec(workers: int) -> dict:
    """STEPS steps of ``controller`` in a TaskVecEnv; everything it returned, and then the error
    a NaN action raises (which ends the envs)."""
    venv = TaskVecEnv(make_env, N, reset_seed, workers=workers)
    try:
        out = {"dims": (venv.num_envs, venv.num_actions, venv.num_obs, venv.max_episode_length,
                        venv.device), "obs0": venv.get_observations(), "steps": []}
        obs = out["obs0"]
        for _ in range(STEPS):
            obs, rew, dones, extras = venv.step(torch.from_numpy(
                controller(obs["policy"].numpy()).astype(np.float32)))
            out["steps"].append((obs.clone(), rew.clone(), dones.clone(),
                                 extras["time_outs"].clone()))
        out["completed"], out["after_pop"] = venv.pop_completed(), venv.pop_completed()
        out["sim_time_s"], out["lengths"] = venv.sim_time_s, venv.episode_length_buf.tolist()
        with pytest.raises(ValueError, match="actions must have shape"):
            venv.step(torch.zeros(N, 3))
        with pytest.raises((RuntimeError, ValueError), match="NaN") as err:
            venv.step(torch.full((N, 2), float("nan")))
        out["nan_error"] = err.type
    finally:
        venv.close()
    return out


@pytest.fixture(scope="module")
def runs():
    return {w: run_vec(w) for w in (0, 2)}


@pytest.mark.parametrize("workers", [0, 2])
def test_vec_env_matches_single_envs(reference, runs, workers):
    run = runs[workers]
    assert run["dims"] == (N, 2, 4, T, "cpu")
    obs0 = run["obs0"]
    assert obs0.batch_size == torch.Size([N]) and set(obs0.keys()) == {"policy", "wrist"}
    for t, (obs, rew, dones, time_outs) in enumerate(run["steps"]):
        assert rew.shape == dones.shape == time_outs.shape == (N,)
        for i in range(N):
            o, w, r, d, to = reference[i][t]
            # float32 actions into the env (rsl_rl's) vs float64 in the reference: the
            # trajectories agree to float32 rounding, not bit for bit
            np.testing.assert_allclose(obs["policy"][i].numpy(), o, atol=1e-5)
            np.testing.assert_allclose(obs["wrist"][i].numpy(), w, atol=1e-5)
            assert rew[i].item() == pytest.approx(r, abs=1e-5)
            assert bool(dones[i]) == d and bool(time_outs[i]) == to
    done = run["completed"]
    assert len(done) == N * (STEPS // T) and all(e["length"] == T for e in done)
    assert sorted(e["seed"] for e in done if e["env"] == 1) == [1000 + k for k in range(5)]
    assert run["after_pop"] == [] and run["sim_time_s"] > 0
    assert run["lengths"] == [STEPS % T] * N


def test_in_process_and_workers_agree_bit_for_bit(runs):
    for a, b in zip(runs[0]["steps"], runs[2]["steps"]):
        assert torch.equal(a[0]["policy"], b[0]["policy"]) and torch.equal(a[1], b[1])
        assert torch.equal(a[0]["wrist"], b[0]["wrist"])


def test_errors_surface_from_workers(runs):
    assert runs[0]["nan_error"] is ValueError          # TaskEnv.step's, in this process
    assert runs[2]["nan_error"] is RuntimeError        # the worker's traceback, re-raised here
    assert split_envs(5, 2) == [3, 2]
    with pytest.raises(ValueError):
        split_envs(1, 2)


def test_workers_get_their_env_factory_as_json_never_pickled():
    """The worker payload is JSON text: an ``EnvSpec`` (task entry point, config, engine)
    round-trips and builds an env that steps exactly like the in-process one; a
    ``functools.partial`` of a module-level function goes by name with its arguments; a lambda
    or closure is refused with what to pass instead."""
    import functools
    import json

    from resbench.baselines.envs.batch import _payload, _unpack, task_wrist
    from resbench.core.config import to_dict
    from resbench.tasks.env import EnvSpec, make_task

    spec_, task = make_task("trigger-lever-v1")
    spec = EnvSpec(spec_.entry_point, to_dict(task.config), "pybullet")
    payload = _payload(spec, 3, task_wrist)
    assert isinstance(payload, str) and json.loads(payload)["n"] == 3
    make_env, n, wrist, end_lost = _unpack(payload)
    assert make_env == spec and n == 3 and wrist is task_wrist and end_lost is False
    assert _unpack(_payload(spec, 3, task_wrist, end_lost=True))[3] is True
    a, b = spec(), make_env()
    try:
        oa, _ = a.reset(seed=7)
        ob, _ = b.reset(seed=7)
        np.testing.assert_array_equal(oa, ob)
        hold = oa[list(a.unwrapped.hold_obs_indices)].astype(np.float64)
        for _ in range(3):
            oa, *_ = a.step(hold)
            ob, *_ = b.step(hold)
        np.testing.assert_array_equal(oa, ob)
    finally:
        a.close()
        b.close()
    toy = json.loads(_payload(make_env_toy := make_toy_reach(7, "pybullet"), 2, None))
    assert toy["env"] == {"call": "toy_envs:_toy_reach", "args": [7, "pybullet"], "kwargs": {}}
    back, _, no_wrist, _ = _unpack(json.dumps(toy))
    assert isinstance(back, functools.partial) and back.func is make_env_toy.func \
        and no_wrist is None
    with pytest.raises(ValueError, match="must be an EnvSpec, a module-level function"):
        _payload(lambda: None, 1, task_wrist)
    with pytest.raises(ValueError, match="wrist function"):
        _payload(spec, 1, lambda env: env)
    with pytest.raises(ValueError, match="JSON arguments|JSON data"):
        _payload(functools.partial(make_toy_reach, object()), 1, None)
    with pytest.raises(ValueError, match="entry_point, config"):
        EnvSpec.from_json('{"task_id": "x"}')


def test_end_lost_ends_an_episode_where_it_can_no_longer_succeed():
    """With ``end_lost`` an episode ends (terminated, no time-out to bootstrap) at the step whose
    ``info["success_possible"]`` is False, and the env restarts with its next seed; without it
    the same episode runs to its time limit."""
    from toy_envs import PointMass, point_wrist

    def run(end_lost: bool) -> tuple[list, list]:
        venv = TaskVecEnv(lambda: PointMass(10, lost_beyond=1.0), 1, lambda i, k: 50 + k,
                          wrist_of=point_wrist, end_lost=end_lost)
        dones, time_outs = [], []
        try:
            for _ in range(12):                    # a = +1: x grows 0.25 a step from |x0| ≤ 0.1
                _, _, d, extras = venv.step(torch.ones(1, 1))
                dones.append(int(d[0]))
                time_outs.append(int(extras["time_outs"][0]))
            return dones, time_outs, venv.pop_completed()
        finally:
            venv.close()

    dones, time_outs, completed = run(True)
    # |x| > 1 first at the 4th step (x0 + 1.0 with x0 > 0) or the 5th (x0 ≤ 0)
    lost = dones.index(1) + 1
    assert lost in (4, 5) and time_outs[lost - 1] == 0
    assert completed[0]["terminated"] and completed[0]["length"] == lost
    assert completed[0]["seed"] == 50 and completed[1]["seed"] == 51   # restarted with the next
    dones, time_outs, completed = run(False)
    assert dones.index(1) == 9 and time_outs[9] == 1 and completed[0]["length"] == 10
    assert not completed[0]["terminated"]


class _ObsPolicy:
    """A stateless policy whose action depends on the whole observation (so an episode that
    ran differently would act differently): the hold action plus a small wobble."""

    stateless = True

    def __init__(self, hold_idx, act_dim: int):
        self.hold_idx, self.act_dim = list(hold_idx), act_dim

    def __call__(self, obs: np.ndarray, step: int) -> np.ndarray:
        obs = np.asarray(obs, dtype=np.float64)
        return obs[self.hold_idx] + 0.01 * np.sin(np.arange(self.act_dim) + 10 * obs.sum())


@pytest.mark.parametrize("backend", ["pybullet", "sapien"])
def test_batched_evaluation_gives_the_outcomes_of_one_env_evaluating_the_seeds_in_turn(backend):
    """``evaluate_batched`` over worker processes (one env each) and over an in-process batch
    returns, for every seed and in the seeds' order, the success, return, length and metrics
    that ``evaluate`` gets from one env running the seeds one after another — on a real hand
    task, where each env of the batch runs a different subset of the seeds than the serial env
    (so an episode must not depend on the episodes its env ran before)."""
    from resbench.baselines.base import evaluate, evaluate_batched
    from resbench.baselines.envs.batch import EnvBatch, WorkerPool
    from resbench.core.config import to_dict
    from resbench.tasks.env import EnvSpec, make_task

    spec_, task = make_task("test-tube-rack-v1")     # its return differs from seed to seed
    spec = EnvSpec(spec_.entry_point, to_dict(task.config), backend)
    seeds = [11, 3, 40]
    env = spec()
    try:
        policy = _ObsPolicy(env.unwrapped.hold_obs_indices, env.action_space.shape[0])
        serial = evaluate(env, policy, seeds)
    finally:
        env.close()
    assert len({o.ret for o in serial}) == len(seeds)      # the episodes differ
    pool = WorkerPool(spec, [1, 1], wrist_of=None)
    try:
        over_workers = evaluate_batched(pool, policy, seeds)
    finally:
        pool.close()
    batch = EnvBatch(spec, 2, wrist_of=None)
    try:
        in_process = evaluate_batched(batch, policy, seeds)
        with pytest.raises(ValueError, match="not marked stateless"):
            evaluate_batched(batch, lambda obs, step: policy(obs, step), seeds)
    finally:
        batch.close()
    for outs in (over_workers, in_process):
        assert [o.to_record() for o in outs] == [o.to_record() for o in serial]
