"""Demonstration datasets: round trip, crash-safe resume, identity checks, subsets."""

from __future__ import annotations

import json
import shutil

import h5py
import numpy as np
import pytest

from resbench.tasks.demos.dataset import (
    DatasetError, DatasetWriter, EpisodeData, dataset_id, load_dataset, partial_dir,
    sidecar_path)
from resbench.tasks.demos.subsets import select_episodes

ENV_INFO = {"task_id": "lever-v1", "backend": "pybullet", "spec": {"noise": 0.1},
            "max_episode_steps": 50, "control_hz": 10, "physics_hz": 1000}
COLLECTOR = {"teacher": "scripted", "noise": 0.1, "code": {"commit": "abc", "dirty": False}}


def episode(seed: int, T: int = 6, obs_dim: int = 5, act_dim: int = 3, success: bool = True,
            strategy: str = "top", noise: float = 0.1) -> EpisodeData:
    g = np.random.default_rng(seed)
    truncated = np.zeros(T, bool)
    truncated[-1] = True
    actions = g.normal(size=(T, act_dim))
    return EpisodeData(obs=g.normal(size=(T + 1, obs_dim)), actions=actions,
                       teacher_actions=actions + g.normal(0.0, noise, size=actions.shape),
                       rewards=g.normal(size=T), terminated=np.zeros(T, bool),
                       truncated=truncated, wrist=g.normal(size=(T + 1, 3)), seed=seed,
                       success=success, strategy=strategy, noise=noise)


def assert_same(a: EpisodeData, b: EpisodeData) -> None:
    for name in ("obs", "actions", "teacher_actions", "rewards", "terminated", "truncated",
                 "wrist"):
        x, y = getattr(a, name), getattr(b, name)
        assert x.dtype == y.dtype and x.shape == y.shape and np.array_equal(x, y), name
    assert (a.seed, a.success, a.strategy, a.noise, a.length) == \
        (b.seed, b.success, b.strategy, b.noise, b.length)
    assert a.ret == pytest.approx(b.ret)


def test_round_trip_keeps_arrays_dtypes_and_metadata(tmp_path):
    path = tmp_path / "demos.h5"
    eps = [episode(10, T=4), episode(11, T=7, success=False, strategy="side", noise=0.3)]
    with DatasetWriter(path, ENV_INFO, COLLECTOR) as w:
        assert [w.append(e) for e in eps] == [0, 1]
    assert not partial_dir(path).exists()
    ds = load_dataset(path)
    assert len(ds) == 2 and ds.env_info == ENV_INFO and ds.collector == COLLECTOR
    assert (ds.obs_dim, ds.act_dim) == (5, 3)
    for i, e in enumerate(eps):
        got = ds.episode(i)
        assert got.obs.dtype == np.float32 and got.terminated.dtype == np.bool_
        assert_same(got, e)
        assert ds.episodes[i] == e.metadata(i)
    assert ds.episodes[1] == {"episode_id": 1, "seed": 11, "success": False,
                              "return": pytest.approx(float(eps[1].rewards.sum(dtype=np.float64))),
                              "strategy": "side", "length": 7, "noise": 0.3}
    side = json.loads(sidecar_path(path).read_text())
    assert side["env_info"] == ENV_INFO and [e["seed"] for e in side["episodes"]] == [10, 11]
    with h5py.File(path) as f:
        assert f["traj_1"].attrs["strategy"] == "side" and f["traj_1/obs"].shape == (8, 5)
    obs, act = ds.transitions([1, 0])
    assert obs.shape == (11, 5) and act.shape == (11, 3)
    assert np.array_equal(obs[:7], eps[1].obs[:-1]) and np.array_equal(act[7:], eps[0].actions)
    _, clean = ds.transitions([1, 0], labels="teacher")
    assert np.array_equal(clean[:7], eps[1].teacher_actions) and not np.array_equal(clean, act)
    with pytest.raises(ValueError, match="labels must be"):
        ds.transitions([0], labels="clean")
    assert ds.transition_episode_ids([1, 0]).tolist() == [1] * 7 + [0] * 4
    wrist = ds.wrist_points([0, 1])
    assert wrist.shape == (13, 3) and np.array_equal(wrist[5:], eps[1].wrist)
    assert len(dataset_id(path)) == 16 and dataset_id(path) == ds.id
    with pytest.raises(ValueError, match="out of range"):
        ds.transitions([2])


def test_resume_after_a_kill_keeps_the_committed_episodes(tmp_path):
    path = tmp_path / "demos.h5"
    w = DatasetWriter(path, ENV_INFO, COLLECTOR)
    for s in range(3):
        w.append(episode(100 + s))
    del w  # killed: never closed
    assert not path.exists() and partial_dir(path).exists()
    with pytest.raises(DatasetError, match="unfinished collection"):
        load_dataset(path)
    # a kill between a shard's rename and the index's: an unlisted shard, and a stray temp file
    shutil.copy(partial_dir(path) / "shard_00002.h5", partial_dir(path) / "shard_00003.h5")
    (partial_dir(path) / ".shard_00004.h5.x.tmp").write_bytes(b"half")
    w = DatasetWriter(path, ENV_INFO, COLLECTOR)
    assert w.n_done == 3 and [e["seed"] for e in w.episodes] == [100, 101, 102]
    assert sorted(p.name for p in partial_dir(path).iterdir()) == [
        "index.json", "shard_00000.h5", "shard_00001.h5", "shard_00002.h5"]
    for s in range(w.n_done, 5):
        w.append(episode(100 + s))
    w.close()
    ds = load_dataset(path)
    assert len(ds) == 5 and [e["seed"] for e in ds.episodes] == [100, 101, 102, 103, 104]
    assert_same(ds.episode(4), episode(104))
    with h5py.File(path) as f:
        assert sorted(f.keys()) == [f"traj_{i}" for i in range(5)]


def test_a_kill_loses_only_the_uncommitted_episodes(tmp_path):
    path = tmp_path / "demos.h5"
    w = DatasetWriter(path, ENV_INFO, COLLECTOR, commit_every=2)
    for s in range(3):
        w.append(episode(s))
    assert w.n_done == 3
    del w
    w = DatasetWriter(path, ENV_INFO, COLLECTOR, commit_every=2)
    assert w.n_done == 2


def test_an_exception_in_the_with_block_keeps_the_partial_for_a_resume(tmp_path):
    path = tmp_path / "demos.h5"
    with pytest.raises(RuntimeError):
        with DatasetWriter(path, ENV_INFO, COLLECTOR, commit_every=10) as w:
            w.append(episode(0))
            raise RuntimeError("simulator crashed")
    assert not path.exists()
    assert DatasetWriter(path, ENV_INFO, COLLECTOR).n_done == 1  # pending episode was committed


def test_a_finished_dataset_can_be_extended_and_a_half_finished_close_is_redone(tmp_path):
    path = tmp_path / "demos.h5"
    with DatasetWriter(path, ENV_INFO, COLLECTOR) as w:
        w.append(episode(0))
        w.append(episode(1))
    first_id = dataset_id(path)
    w = DatasetWriter(path, ENV_INFO, COLLECTOR)
    assert w.n_done == 2
    w.append(episode(2))
    assert len(load_dataset(path)) == 2  # the finished file is untouched until close
    w.close()
    assert len(load_dataset(path)) == 3 and dataset_id(path) != first_id
    # a kill inside close after the HDF5 rename, before the sidecar: the pair disagrees, the
    # .partial directory is still there, and reopening + closing finishes the job
    w = DatasetWriter(path, ENV_INFO, COLLECTOR)
    w.append(episode(3))
    side = sidecar_path(path).read_text()
    shutil.copytree(partial_dir(path), tmp_path / "saved.partial")
    w.close()
    sidecar_path(path).write_text(side)
    shutil.copytree(tmp_path / "saved.partial", partial_dir(path))
    with pytest.raises(DatasetError, match="disagree"):
        load_dataset(path)
    w = DatasetWriter(path, ENV_INFO, COLLECTOR)
    assert w.n_done == 4
    w.close()
    assert [e["seed"] for e in load_dataset(path).episodes] == [0, 1, 2, 3]


def test_resume_with_another_env_info_or_collector_is_an_error(tmp_path):
    path = tmp_path / "demos.h5"
    w = DatasetWriter(path, ENV_INFO, COLLECTOR)
    w.append(episode(0))
    with pytest.raises(DatasetError, match=r"another env_info \(spec.noise: stored 0.1, given "
                                           r"0.2\)"):
        DatasetWriter(path, dict(ENV_INFO, spec={"noise": 0.2}), COLLECTOR)
    w.close()
    before = path.read_bytes()
    with pytest.raises(DatasetError, match="another collector"):
        DatasetWriter(path, ENV_INFO, dict(COLLECTOR, teacher="other"))
    assert path.read_bytes() == before and not partial_dir(path).exists()
    path.with_name("foreign.h5").write_bytes(b"not ours")
    with pytest.raises(DatasetError, match="not overwriting"):
        DatasetWriter(path.with_name("foreign.h5"), ENV_INFO, COLLECTOR)


@pytest.mark.parametrize("change, message", [
    (dict(obs=np.zeros((6, 5))), r"obs must have one row more than actions"),
    (dict(actions=np.zeros(6)), r"actions must be 2-D"),
    (dict(rewards=np.zeros(5)), r"rewards must have shape \(6,\)"),
    (dict(teacher_actions=np.zeros((5, 3))), r"teacher_actions must have the shape of actions"),
    (dict(wrist=np.zeros((7, 2))), r"wrist must have shape \(7, 3\)"),
    (dict(terminated=np.array([0, 0, 1, 0, 0, 0])), r"ends at step 2"),
    (dict(truncated=np.full(6, 0.5)), r"truncated must hold booleans"),
    (dict(obs=np.full((7, 5), np.nan)), r"obs holds a non-finite value"),
    (dict(seed=1.5), r"seed must be an integer"),
    (dict(noise=-1.0), r"noise must be a finite number ≥ 0"),
])
def test_bad_episodes_are_clear_errors(change, message):
    e = episode(0)
    fields = dict(obs=e.obs, actions=e.actions, teacher_actions=e.teacher_actions,
                  rewards=e.rewards, terminated=e.terminated,
                  truncated=e.truncated, wrist=e.wrist, seed=0, success=True, strategy="top",
                  noise=0.1)
    with pytest.raises(ValueError, match=message):
        EpisodeData(**{**fields, **change})


def test_an_episode_of_other_dims_is_refused(tmp_path):
    w = DatasetWriter(tmp_path / "d.h5", ENV_INFO, COLLECTOR)
    w.append(episode(0))
    with pytest.raises(ValueError, match=r"obs/action dims \(4, 3\), the dataset has \(5, 3\)"):
        w.append(episode(1, obs_dim=4))


# ----------------------------------------------------------------------------- subsets
# (id, success, return): successful ones by return are 6 (0.5), 1 (1.0), 3 (2.0), 4 (2.0),
# 0 (3.0), 7 (9.0); ties in return are ordered by id.
TABLE = [(0, True, 3.0), (1, True, 1.0), (2, False, 50.0), (3, True, 2.0), (4, True, 2.0),
         (5, False, -1.0), (6, True, 0.5), (7, True, 9.0)]
EPISODES = [{"episode_id": i, "seed": 100 + i, "success": s, "return": r, "strategy": "a",
             "length": 5, "noise": 0.0} for i, s, r in TABLE]


@pytest.mark.parametrize("how, n, expected", [
    ("all", None, [0, 1, 2, 3, 4, 5, 6, 7]),
    ("successful", None, [0, 1, 3, 4, 6, 7]),
    ("highest", 2, [0, 7]),
    ("lowest", 3, [1, 3, 6]),       # 6, 1, then 3 before 4 (tie at 2.0)
    ("middle", 2, [3, 4]),           # m = 6: positions 2, 3
    ("middle", 3, [1, 3, 4]),        # positions 1, 2, 3
    ("highest", 6, [0, 1, 3, 4, 6, 7]),
])
def test_select_episodes_by_hand(how, n, expected):
    assert select_episodes(EPISODES, how, n) == expected


def test_select_random_draws_successful_ones_with_the_rng():
    a = select_episodes(EPISODES, "random", 3, np.random.default_rng(0))
    assert a == select_episodes(EPISODES, "random", 3, np.random.default_rng(0))
    assert len(a) == 3 and set(a) <= {0, 1, 3, 4, 6, 7} and a == sorted(a)
    draws = {tuple(select_episodes(EPISODES, "random", 3, np.random.default_rng(s)))
             for s in range(30)}
    assert len(draws) > 5


@pytest.mark.parametrize("how, n, message", [
    ("highest", 7, r"only 6 successful episodes qualify"),
    ("random", 7, r"only 6 successful"),
    ("middle", 0, r"needs n ≥ 1"),
    ("all", 3, r"pass n=None"),
    ("highst", 2, r"Did you mean 'highest'"),
])
def test_select_episodes_errors(how, n, message):
    with pytest.raises(ValueError, match=message):
        select_episodes(EPISODES, how, n, np.random.default_rng(0))


def test_a_kill_while_removing_the_partial_directory_leaves_garbage_only(tmp_path):
    path = tmp_path / "demos.h5"
    with DatasetWriter(path, ENV_INFO, COLLECTOR) as w:
        w.append(episode(0))
    partial_dir(path).mkdir()  # close removed index.json, then died removing the shards
    (partial_dir(path) / "shard_00000.h5").write_bytes(b"leftover")
    w = DatasetWriter(path, ENV_INFO, COLLECTOR)
    assert w.n_done == 1
    w.append(episode(1))
    w.close()
    assert [e["seed"] for e in load_dataset(path).episodes] == [0, 1]
