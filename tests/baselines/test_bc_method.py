"""The ``bc`` method end to end on the toy teacher task (``tests/tasks/toy_reach.py``): a cell
collects (and caches) the teacher's dataset from training seeds, fits BC, saves a loadable
policy, and the runner scores it; a broken policy could not pass the same bar."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tasks"))
import toy_reach  # noqa: E402  (tests/tasks/toy_reach.py)

from resbench.baselines.priors.bc_method import BcMethodConfig, load_policy  # noqa: E402
from resbench.baselines.methods import POLICY_LOADERS, resolve_method  # noqa: E402
from resbench.cell import Cell, CellError, resolve_cell  # noqa: E402
from resbench.cli import main  # noqa: E402
from resbench.protocol import Protocol  # noqa: E402
from resbench.results.records import load_record  # noqa: E402
from resbench.runner import make_env_factory, run_cell, score_policy  # noqa: E402
from resbench.core.config import ConfigError, apply_overrides  # noqa: E402
from resbench.tasks.demos.dataset import load_dataset  # noqa: E402

BACKEND = "sapien"   # the faster engine on this two-link toy
BC = {"hidden_sizes": [64, 64], "epochs": 100, "batch_size": 64, "learning_rate": 3e-3}
EVAL = {"eval_episodes": 20, "curve_episodes": 1}
CELL = Cell(task="toy-reach", method="bc", backend=BACKEND, seed=1,
            overrides={"method": {"demos": 60, "bc": BC}, "protocol": EVAL})


def dataset_of(extra: dict) -> Path:
    """The cached dataset a record names (``dataset_file``: relative to the cache root)."""
    from resbench.datasets import teacher_cache_dir
    return teacher_cache_dir().parent / extra["dataset_file"]


@pytest.fixture(scope="module")
def toy(tmp_path_factory):
    mp = pytest.MonkeyPatch()
    mp.setenv("RESBENCH_CACHE", str(tmp_path_factory.mktemp("cache")))
    with toy_reach.toy_reach_registered() as spec:
        yield spec
    mp.undo()


@pytest.fixture(scope="module")
def trained(toy, tmp_path_factory):
    work = tmp_path_factory.mktemp("work")
    return run_cell(CELL, work_dir=work, keep_policy=True), work


def test_bc_is_a_fixed_budget_method_with_a_saved_policy_class():
    spec = resolve_method("bc")
    assert not spec.learns and spec.summary
    assert POLICY_LOADERS["bc"] == "resbench.baselines.priors.bc_method:load_policy"


def test_bc_reaches_the_goal_on_held_out_episodes(trained):
    rec, work = trained
    assert rec["cell"]["train_episodes"] == 0 and len(rec["episodes"]) == 20
    assert [e["seed"] for e in rec["episodes"]] == Protocol(**EVAL).eval_seeds(1)
    # 20/20 on this seed (≥ 95 % on seeds 1-7 when tuned); a policy that ignores the goal
    # scores ~1 % (test_a_goal_blind_policy_fails_the_same_bar)
    assert rec["success_rate"] >= 0.85, [e["metrics"] for e in rec["episodes"]]
    x = rec["extra"]
    assert x["dataset_episodes"] == 60 and x["teacher_success_rate"] == 1.0
    assert x["subset"] == "successful" and x["episode_ids"] == list(range(60))
    assert x["n_transitions"] == 60 * 20
    # standardised targets (the offset from the held position): predicting the mean scores 1
    assert 0 < x["final_train_mse"] < 0.2 and 0 < x["final_val_mse"] < 0.2
    ds = load_dataset(dataset_of(x))
    assert ds.id == x["dataset_id"] and ds.env_info["backend"] == BACKEND
    # the demonstrations start from training seeds, never from the evaluation set
    assert [e["seed"] for e in ds.episodes] == Protocol.train_seeds(1, 60)
    assert x["dataset_file"].startswith("teacher-datasets/")   # no machine path in the record


def test_a_goal_blind_policy_fails_the_same_bar(trained, toy):
    """The mean demonstrated action, whatever the goal: what a BC that learned nothing of the
    goal would do."""
    rec, _ = trained
    ds = load_dataset(dataset_of(rec["extra"]))
    mean = ds.transitions(range(len(ds)))[1].mean(0)
    rc = resolve_cell(CELL)
    blind = score_policy(rc, lambda obs, step: mean, [], {}, make_env_factory(rc), 0.0)
    assert blind["success_rate"] <= 0.1


def test_the_saved_policy_loads_from_safetensors_and_json_and_acts_the_same(trained):
    rec, work = trained
    assert rec["extra"]["checkpoint"] == str(work)
    meta = json.loads((work / "policy.json").read_text())
    assert meta["policy_class"] == "bc" and meta["max_episode_steps"] == 20
    assert meta["seed"] == 1 and meta["method_config"]["demos"] == 60
    # the runner's provenance, merged into BC's own sidecar
    assert meta["method"] == "bc" and meta["task"] == "toy-reach-v1"
    assert meta["trained_on"] == BACKEND and meta["spec_hash"] == rec["spec_hash"]
    assert meta["dataset_id"] == rec["extra"]["dataset_id"]
    assert sorted(p.name for p in work.iterdir()) == ["policy.json", "policy.safetensors"]
    policy, ident = load_policy(work, None, 20)
    assert ident["class"] == "bc" and ident["dataset_id"] == rec["extra"]["dataset_id"]
    obs = np.random.default_rng(0).uniform(-1, 1, (5, 4))
    assert np.array_equal(policy(obs, 0), rec["_policy"](obs, 0))
    with pytest.raises(ValueError, match="trained with 20-step episodes"):
        load_policy(work, None, 30)


def test_benchmark_eval_scores_the_checkpoint_like_the_run(trained, tmp_path, capsys):
    rec, work = trained
    args = ["eval", "toy-reach", "--policy", str(work), "--backend", BACKEND, "--seeds", "1",
            "--out", str(tmp_path), "--set", "protocol.eval_episodes=20",
            "--set", "protocol.curve_episodes=1"]
    assert main(args) == 0
    [path] = tmp_path.rglob("seed1-*.json")
    again = load_record(path)
    assert [e["success"] for e in again["episodes"]] == [e["success"] for e in rec["episodes"]]
    assert again["spec"]["method"]["config"]["policy"]["policy_class"] == "bc"


def test_a_given_dataset_file_is_used_instead_of_collecting(trained, tmp_path):
    rec, _ = trained
    path = str(dataset_of(rec["extra"]))
    cell = Cell(task="toy-reach", method="bc", backend=BACKEND, seed=1, overrides={
        "method": {"dataset": path, "subset": "random", "subset_n": 20,
                   "bc": {**BC, "epochs": 5}}, "protocol": EVAL})
    other = run_cell(cell)
    x = other["extra"]
    assert x["dataset_file"] == rec["extra"]["dataset_file"]
    assert x["dataset_id"] == rec["extra"]["dataset_id"]
    assert len(x["episode_ids"]) == 20 and x["n_transitions"] == 400
    assert x["episode_ids"] == sorted(x["episode_ids"])
    assert x["episode_ids"] == run_cell(cell)["extra"]["episode_ids"]   # seeded by the cell
    assert Path(x["checkpoint"]).name.startswith("resbench-bc-")      # no work_dir: a temp dir


def test_dataset_seed_shares_one_collection_across_cells(trained):
    """Two cells of other root seeds with ``dataset_seed`` = 1 train on the collection of
    cell seed 1 (the same file), each drawing its own subset from it."""
    rec, _ = trained
    path = rec["extra"]["dataset_file"]
    picks = []
    for seed in (2, 3):
        cell = Cell(task="toy-reach", method="bc", backend=BACKEND, seed=seed, overrides={
            "method": {"demos": 60, "dataset_seed": 1, "subset": "random", "subset_n": 20,
                       "bc": {**BC, "epochs": 2}}, "protocol": EVAL})
        x = run_cell(cell)["extra"]
        assert x["dataset_file"] == path
        picks.append(x["episode_ids"])
    assert picks[0] != picks[1]
    own = run_cell(Cell(task="toy-reach", method="bc", backend=BACKEND, seed=2, overrides={
        "method": {"demos": 60, "bc": {**BC, "epochs": 2}}, "protocol": EVAL}))
    assert own["extra"]["dataset_file"] != path             # without it: the cell's own seeds


def test_bc_cells_have_no_training_budget(toy):
    with pytest.raises(CellError, match="does not train"):
        resolve_cell(Cell(task="toy-reach", method="bc", backend=BACKEND, seed=0,
                          train_episodes=5))
    assert resolve_cell(Cell(task="toy-reach", method="bc", backend=BACKEND, seed=0)) \
        .cell.train_episodes == 0


def test_bc_on_a_task_without_a_teacher_says_so():
    with pytest.raises(ValueError, match="block-insertion-v1 has no scripted teacher"):
        run_cell(Cell(task="block-insertion", method="bc", backend="pybullet", seed=0,
                      overrides={"task": {"episode_seconds": 1.0}}))


@pytest.mark.parametrize("overrides, message", [
    ({"demos": 0}, "demos = 0 must be an integer >= 1"),
    ({"noise": -0.1}, "noise = -0.1 must be a finite number >= 0"),
    ({"subset": "best"}, "expected one of"),
    ({"subset_n": 5}, "subset_n = 5 with subset = 'successful'"),
    ({"subset": "highest"}, "needs subset_n >= 1"),
    ({"dataset": "x.h5", "demos": 10}, "demos and noise .* must stay at their defaults"),
    ({"dataset_seed": -2}, "dataset_seed = -2 must be an integer >= 0"),
    ({"bc": {"epochs": 0}}, "epochs must be an integer"),
    ({"demo": 10}, "Did you mean demos"),
])
def test_config_errors(overrides, message):
    with pytest.raises(ConfigError, match=message):
        apply_overrides(BcMethodConfig(), overrides, "method.bc")


def test_bc_dart_is_the_dart_prior_and_residual_ppo_starts_from_it():
    from resbench.baselines.ppo.config import ResidualPpoConfig
    from resbench.baselines.priors.bc_method import DART_PRIOR, BcMethodConfig

    spec = resolve_method("bc-dart")
    assert spec.config == DART_PRIOR and not spec.learns
    assert ResidualPpoConfig().prior == BcMethodConfig(**DART_PRIOR)
