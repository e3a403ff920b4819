"""The teacher-dataset collector on a toy task (``toy_reach``): seeds from the protocol's training
stream, strategies and noise as asked, resumable to the same data, and ``benchmark demos``."""

from __future__ import annotations

import json

import numpy as np
import pytest

import toy_reach
from resbench.cli import main
from resbench.datasets import teacher_dataset_for, teacher_seeds
from resbench.protocol import Protocol
from resbench.tasks.demos.collect import (CollectionError, collect_dataset, dataset_info,
                                          episode_rngs, run_episode)
from resbench.tasks.demos.dataset import DatasetError, load_dataset, partial_dir
from resbench.tasks.env import TaskEnv
from resbench.tasks.registry import TaskSpec, resolve

BACKEND = "pybullet"
ROOT = 5
N = 6


@pytest.fixture(scope="module")
def toy():
    with toy_reach.toy_reach_registered() as spec:
        yield spec


def _collect(path, noise=0.0, n=N, **kw):
    seeds, source = teacher_seeds(ROOT, n)
    return collect_dataset("toy-reach", BACKEND, path, n, noise, seeds, seed_source=source, **kw)


@pytest.fixture(scope="module")
def clean(toy, tmp_path_factory):
    """N noise-free episodes of the root seed ROOT."""
    return load_dataset(_collect(tmp_path_factory.mktemp("clean") / "clean.h5"))


def _arrays(ds):
    return [{k: getattr(ds.episode(i), k) for k in
             ("obs", "actions", "rewards", "terminated", "truncated", "wrist")}
            for i in range(len(ds))]


def test_the_teacher_field_round_trips_and_is_left_out_when_empty(toy):
    assert TaskSpec.from_json(toy.to_json()) == toy
    assert json.loads(toy.to_json())["teacher_entry_point"] == "toy_reach:make_teacher"
    block = resolve("block-insertion")
    assert "teacher_entry_point" not in block.to_dict()   # old spec hashes stay valid
    assert TaskSpec.from_json(block.to_json()) == block


def test_a_dataset_of_training_seeds_with_strategies_and_metadata(clean):
    ds = clean
    assert len(ds) == N
    seeds = [e["seed"] for e in ds.episodes]
    assert seeds == Protocol.train_seeds(ROOT, N)
    assert not set(seeds) & set(Protocol().eval_seeds(ROOT))        # never an evaluation start
    assert {e["strategy"] for e in ds.episodes} == {"direct", "sequential"}  # for these seeds
    assert all(e["success"] for e in ds.episodes)                   # noise 0: the teacher is
    assert all(e["noise"] == 0.0 and e["length"] == 20 for e in ds.episodes)  # perfect here
    ep = ds.episode(0)
    assert ep.obs.shape == (21, 4) and ep.actions.shape == (20, 2) and ep.wrist.shape == (21, 3)
    assert ep.truncated[-1] and not ep.truncated[:-1].any() and not ep.terminated.any()
    assert ep.ret == pytest.approx(ds.episodes[0]["return"])
    # the wrist hook at every observation: the outer link's origin, on the second joint,
    # 0.1 m from the first joint's axis at its angle q1, 0.1 m up
    q1 = ep.obs[:, 0]
    np.testing.assert_allclose(ep.wrist, np.c_[0.1 * np.cos(q1), 0.1 * np.sin(q1),
                                               np.full_like(q1, 0.1)], atol=1e-5)
    info = ds.env_info
    assert info["task_id"] == "toy-reach-v1" and info["backend"] == BACKEND
    assert info["task_spec"]["teacher_entry_point"] == "toy_reach:make_teacher"
    assert info["task_config"]["success_tol"] == 0.1 and info["max_episode_steps"] == 20
    assert info["observation_shape"] == [4]
    assert info["action_space"] == {"shape": [2], "low": [-3.0, -3.0], "high": [3.0, 3.0]}
    assert info["physics_dt"] == pytest.approx(1 / 240) and info["control_substeps"] == 24
    assert info["policy_rate_hz"] == pytest.approx(10.0)
    col = ds.collector
    assert col["teacher"] == "toy_reach:make_teacher" and col["noise"] == 0.0
    assert col["n"] == N and col["strategy"] is None
    assert col["seeds"]["first"] == Protocol.train_seeds(ROOT, 1)[0]
    assert "train_seeds(root_seed=5, n=6)" in col["seeds"]["source"]


def _clean_actions(env, teacher, ds, i) -> np.ndarray:
    """The teacher's noise-free actions along episode ``i`` of ``ds``: replay its executed
    actions from its seed, with the teacher planned from the same plan rng, and ask the
    teacher at every recorded state."""
    ep = ds.episode(i)
    env.reset(seed=ep.seed)
    teacher.reset(env, ep.strategy, episode_rngs(ep.seed, ep.noise)[1])
    clean = []
    for t, a in enumerate(ep.actions):
        clean.append(teacher.act(env, t))
        obs, *_ = env.step(a)
        np.testing.assert_allclose(obs, ep.obs[t + 1], atol=1e-5)   # the same states again
    return np.array(clean)


def test_noise_adds_gaussian_noise_of_the_given_std_to_the_executed_actions(clean, tmp_path):
    sigma = 0.05
    noisy = load_dataset(_collect(tmp_path / "noisy.h5", noise=sigma))
    # the strategy and the plan of a seed do not depend on the noise
    assert [e["strategy"] for e in noisy.episodes] == [e["strategy"] for e in clean.episodes]
    env = TaskEnv("toy-reach", BACKEND)
    try:
        teacher = toy_reach.make_teacher(env.task)
        replayed = [_clean_actions(env, teacher, noisy, i) for i in range(N)]
        d = np.concatenate([noisy.episode(i).actions - replayed[i] for i in range(N)]).ravel()
        for i in range(N):   # the recorded teacher labels are the replayed noise-free actions
            np.testing.assert_allclose(noisy.episode(i).teacher_actions, replayed[i], atol=1e-5)
        d0 = np.concatenate([clean.episode(i).actions - _clean_actions(env, teacher, clean, i)
                             for i in range(N)]).ravel()
    finally:
        env.close()
    assert d.size == N * 20 * 2
    assert np.std(d) == pytest.approx(sigma, rel=0.2)
    assert abs(np.mean(d)) < 4 * sigma / np.sqrt(d.size)
    assert np.abs(d0).max() < 1e-5                       # noise 0: the teacher's own actions
    assert all(e["noise"] == sigma for e in noisy.episodes)
    # the same collection is reproducible draw for draw
    again = load_dataset(_collect(tmp_path / "again.h5", noise=sigma))
    assert all(np.array_equal(a["actions"], b["actions"])
               for a, b in zip(_arrays(noisy), _arrays(again)))


def test_a_fixed_strategy_is_used_for_every_episode(toy, tmp_path):
    ds = load_dataset(_collect(tmp_path / "o.h5", n=3, strategy="sequential"))
    assert [e["strategy"] for e in ds.episodes] == ["sequential"] * 3
    with pytest.raises(CollectionError, match="no strategy 'zigzag'.*direct, sequential"):
        _collect(tmp_path / "z.h5", n=3, strategy="zigzag")
    assert not (tmp_path / "z.h5").exists() and not partial_dir(tmp_path / "z.h5").exists()


def test_an_interrupted_collection_resumes_to_the_same_data(clean, tmp_path):
    path = tmp_path / "resumed.h5"
    calls = []

    def stop_after_3(done, total, msg):
        calls.append((done, total, msg))
        if done == 3:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        _collect(path, progress=stop_after_3)
    assert not path.exists() and partial_dir(path).exists()
    assert calls[0][:2] == (0, N) and calls[-1][:2] == (3, N) and "3/3 (100%)" in calls[-1][2]
    seen = []
    _collect(path, progress=lambda d, t, m: seen.append(d))
    assert seen == [3, 4, 5, 6]                       # continued after the 3 done episodes
    ds = load_dataset(path)
    assert not partial_dir(path).exists() and ds.episodes == clean.episodes
    assert all(all(np.array_equal(a[k], b[k]) for k in a)
               for a, b in zip(_arrays(ds), _arrays(clean)))
    # a finished dataset is returned as it is; another seed list is refused, nothing changed
    before = path.stat().st_mtime_ns
    _collect(path)
    assert path.stat().st_mtime_ns == before
    with pytest.raises(DatasetError, match="another collector"):
        collect_dataset("toy-reach", BACKEND, path, N, 0.0, teacher_seeds(ROOT + 1, N)[0],
                        seed_source=teacher_seeds(ROOT + 1, N)[1])
    assert path.stat().st_mtime_ns == before


def test_bad_inputs_are_clear_errors(toy, tmp_path):
    seeds = Protocol.train_seeds(0, 2)
    with pytest.raises(CollectionError, match="block-insertion-v1 has no scripted teacher"):
        collect_dataset("block-insertion", BACKEND, tmp_path / "b.h5", 2, 0.0, seeds)
    with pytest.raises(CollectionError, match="no wrist_position"):
        collect_dataset("toy-reach-nowrist", BACKEND, tmp_path / "w.h5", 2, 0.0, seeds)
    with pytest.raises(CollectionError, match="does not support engine 'sapien'"):
        collect_dataset("toy-reach-nowrist", "sapien", tmp_path / "w.h5", 2, 0.0, seeds)
    with pytest.raises(CollectionError, match="finite number ≥ 0"):
        collect_dataset("toy-reach", BACKEND, tmp_path / "n.h5", 2, -0.1, seeds)
    with pytest.raises(CollectionError, match="one reset seed per episode"):
        collect_dataset("toy-reach", BACKEND, tmp_path / "n.h5", 3, 0.0, seeds)
    with pytest.raises(CollectionError, match="seeds repeat"):
        collect_dataset("toy-reach", BACKEND, tmp_path / "n.h5", 2, 0.0, [seeds[0]] * 2)
    assert list(tmp_path.iterdir()) == []


def test_the_cache_collects_once_per_env_and_collector(clean, tmp_path):
    spec = resolve("toy-reach")
    cfg = toy_reach.ToyReachConfig()
    a = teacher_dataset_for(spec, cfg, BACKEND, N, 0.0, ROOT, root=tmp_path)
    assert a.parent == tmp_path and a.name.startswith("toy-reach-v1-pybullet-n6-")
    assert load_dataset(a).episodes == clean.episodes
    mtime = a.stat().st_mtime_ns
    with pytest.MonkeyPatch.context() as mp:   # a cache hit builds no engine
        mp.setattr("resbench.tasks.env.TaskEnv", lambda *a, **kw: pytest.fail("env built"))
        assert teacher_dataset_for(spec, cfg, BACKEND, N, 0.0, ROOT, root=tmp_path) == a
    assert a.stat().st_mtime_ns == mtime                              # reused, not rewritten
    env_info, _ = dataset_info("toy-reach", BACKEND, N, 0.0, Protocol.train_seeds(ROOT, N))
    assert env_info == load_dataset(a).env_info
    other = toy_reach.ToyReachConfig(success_tol=0.04)
    b = teacher_dataset_for(spec, other, BACKEND, 2, 0.0, ROOT, root=tmp_path)
    assert b != a and load_dataset(b).env_info["task_config"]["success_tol"] == 0.04
    c = teacher_dataset_for(spec, cfg, BACKEND, 2, 0.01, ROOT, root=tmp_path)
    assert c not in (a, b) and load_dataset(c).collector["noise"] == 0.01


def test_benchmark_demos_writes_the_dataset_and_a_rerun_resumes(toy, tmp_path, monkeypatch,
                                                                capsys):
    import resbench.tasks.demos.collect as collect
    args = ["demos", "toy-reach", "--n", "4", "--noise", "0.01", "--backend", BACKEND,
            "--seed", "2", "--out", str(tmp_path)]
    real, calls = collect.run_episode, []

    def interrupted(*a, **kw):
        calls.append(1)
        if len(calls) == 3:
            raise KeyboardInterrupt
        return real(*a, **kw)

    monkeypatch.setattr(collect, "run_episode", interrupted)
    assert main(args) == 130                              # interrupted after 2 episodes
    monkeypatch.setattr(collect, "run_episode", real)
    path = tmp_path / "toy-reach-v1-pybullet-n4-noise0.01-seed2.h5"
    assert not path.exists() and partial_dir(path).exists()
    capsys.readouterr()
    assert main(args) == 0
    out = capsys.readouterr().out
    assert str(path) in out and "teacher success 4/4 (100%)" in out and "wall time" in out
    assert "resumed after 2 episodes" in out
    ds = load_dataset(path)
    assert [e["seed"] for e in ds.episodes] == Protocol.train_seeds(2, 4)
    assert ds.collector["noise"] == 0.01 and path.with_suffix(".json").is_file()


@pytest.mark.parametrize("args, fragment", [
    (["--noise", "-1"], "-1 must be a finite number >= 0"),
    (["--noise", "nan"], "nan must be a finite number >= 0"),
    (["--backend", "pybulet"], "Did you mean 'pybullet'"),
    ([], "--backend is required for toy-reach-v1"),
    (["--backend", BACKEND, "--strategy", "zigzag"], "no strategy 'zigzag'"),
    (["--backend", BACKEND, "--set", "task.success_tol=abc"], "expected a finite number"),
])
def test_benchmark_demos_bad_inputs_exit_2_with_one_line(toy, tmp_path, capsys, args, fragment):
    try:
        code = main(["demos", "toy-reach", "--n", "2", "--out", str(tmp_path), *args])
    except SystemExit as e:   # argparse's own errors
        code = e.code
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and fragment in err[0], err
    assert list(tmp_path.iterdir()) == []


def test_labels_stay_inside_the_action_space_when_the_teacher_commands_past_it(toy):
    """A teacher may command a joint past its limit (test-tube-rack's thumb: 1.4 rad against
    1.396); the dataset records the label clipped to the space, as the executed action is."""
    env = TaskEnv("toy-reach", BACKEND)
    try:
        inner = toy_reach.make_teacher(env.task)
        high = np.asarray(env.action_space.high, np.float64)

        class Overshoot:
            strategies = inner.strategies

            def reset(self, env, strategy, rng):
                inner.reset(env, strategy, rng)

            def act(self, env, step):
                return high + 0.5

        ep = run_episode(env, Overshoot(), seed=1, noise=0.0)
    finally:
        env.close()
    assert np.isfinite(high).all()
    np.testing.assert_array_equal(ep.teacher_actions, np.broadcast_to(high, ep.actions.shape))
    np.testing.assert_array_equal(ep.actions, ep.teacher_actions)
