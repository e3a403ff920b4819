"""Residual PPO (rsl-rl-lib): the composition, the PPO subclass's seam, a short run that learns,
and the three methods end to end on the toy teacher task."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from tensordict import TensorDict

sys.path.insert(0, str(Path(__file__).resolve().parent))
from toy_envs import PointMass, point_wrist, toy_reach  # noqa: E402

from resbench.baselines.base import evaluate  # noqa: E402
from resbench.baselines.methods import POLICY_LOADERS, resolve_method  # noqa: E402
from resbench.baselines.envs.rsl_vec_env import TaskVecEnv  # noqa: E402
from resbench.baselines.ppo.algorithm import UncertaintyLossPPO  # noqa: E402
from resbench.baselines.ppo.config import ResidualPpoConfig  # noqa: E402
from resbench.baselines.ppo.method import checkpoint_iterations  # noqa: E402
from resbench.baselines.ppo.runner import make_runner, train_cfg  # noqa: E402
from resbench.baselines.residual.bc_composition import ResidualPolicy, ResidualVecEnv  # noqa: E402
from resbench.baselines.residual.uncertainty import DemoUncertainty  # noqa: E402
from resbench.cell import Cell, resolve_cell  # noqa: E402
from resbench.runner import make_env_factory, run_cell  # noqa: E402
from resbench.core.entry_points import load_entry_point  # noqa: E402

torch.set_num_threads(1)
LOW, HIGH = np.array([-1.0], np.float32), np.array([1.0], np.float32)
SMALL = dict(residual_scale=(1.0,), workers=0, envs_per_worker=16, num_steps_per_env=20,
             hidden_dims=(32, 32), learning_rate=3e-3,
             init_std=0.5)  # the point mass starts from a useless prior: explore widely


class ConstantPrior:
    """π_IL(o) = v for every observation (a stand-in for a BcPolicy)."""

    def __init__(self, v: float):
        self.v = v

    def act(self, obs):
        o = np.atleast_2d(obs)
        return np.full((len(o), 1), self.v, np.float32)


def point_venv(prior: ConstantPrior, reward_coef: float = 0.0, n: int = 16) -> ResidualVecEnv:
    inner = TaskVecEnv(lambda: PointMass(10), n, lambda i, k: 1000 * i + k, wrist_of=point_wrist)
    sigma = DemoUncertainty(np.zeros((1, 3)))                 # σ = |x|
    return ResidualVecEnv(inner, prior.act, np.ones(1, np.float32), sigma, LOW, HIGH,
                          reward_coef=reward_coef)


def test_composition_executes_the_prior_plus_the_bounded_residual():
    venv = point_venv(ConstantPrior(0.5), reward_coef=2.0, n=2)
    obs = venv.get_observations()
    assert set(obs.keys()) == {"policy", "wrist", "sigma", "prior_action"}
    x0 = obs["policy"][:, 0].numpy().astype(np.float64)
    np.testing.assert_allclose(obs["sigma"][:, 0].numpy(), np.abs(x0), rtol=1e-6)
    u = torch.tensor([[0.3], [5.0]])
    obs1, rew, _, extras = venv.step(u)
    a_res = np.tanh(u.numpy()[:, 0].astype(np.float64))          # c = 1
    a = np.clip(0.5 + a_res, -1, 1)                               # env 1: 0.5 + 0.9999 → 1
    x1 = x0 + 0.25 * a
    np.testing.assert_allclose(obs1["policy"][:, 0].numpy(), x1, atol=1e-6)
    g = obs["policy"][:, 1].numpy()
    # r + α σ(s) ‖a_res‖ with the residual executed: env 1's is cut at the bound, 1 − 0.5
    executed = a - 0.5
    assert executed[1] == 0.5 and executed[0] == pytest.approx(a_res[0])
    expected = -np.abs(x1 - g) + 2.0 * np.abs(x0) * np.abs(executed)
    np.testing.assert_allclose(rew.numpy(), expected, atol=1e-5)
    assert "time_outs" not in extras                   # the horizon is a true terminal here
    # the clip's diagnostics: 2 env steps, env 1's residual cut; the bonus before the clip
    counts = venv.clip_counts
    assert (counts["env_steps"], counts["clipped_steps"]) == (2, 1)
    assert counts["bonus_unclipped_sum"] == pytest.approx(
        float(np.sum(2.0 * np.abs(x0) * np.abs(a_res))), rel=1e-5)
    assert venv.bonus_sum == pytest.approx(float(np.sum(2.0 * np.abs(x0) * np.abs(executed))),
                                           rel=1e-5)
    venv.close()


def test_the_success_bonus_is_paid_on_the_step_that_ends_a_successful_episode():
    """``success_bonus``: the reward of the step whose episode ends in success gets the bonus;
    every other step's reward is the task's. The prior steers the point mass onto its goal."""
    class Homing:
        def act(self, obs):
            o = np.atleast_2d(obs)
            return np.clip((o[:, 1:2] - o[:, :1]) / 0.25, -1, 1).astype(np.float32)

    def rewards(bonus: float) -> tuple[np.ndarray, np.ndarray]:
        inner = TaskVecEnv(lambda: PointMass(10), 3, lambda i, k: 1000 * i + k,
                           wrist_of=point_wrist)
        venv = ResidualVecEnv(inner, Homing().act, np.ones(1, np.float32),
                              DemoUncertainty(np.zeros((1, 3))), LOW, HIGH, success_bonus=bonus)
        try:
            out = [venv.step(torch.zeros(3, 1)) for _ in range(10)]
        finally:
            venv.close()
        return np.stack([o[1].numpy() for o in out]), np.stack([o[3]["successes"].numpy()
                                                                for o in out])

    plain, succ = rewards(0.0)
    with_bonus, succ_b = rewards(7.0)
    np.testing.assert_array_equal(succ, succ_b)
    assert succ[-1].sum() >= 1 and succ[:-1].sum() == 0       # success only at the time limit
    np.testing.assert_allclose(with_bonus - plain, 7.0 * succ, atol=1e-6)


def _run_one_iteration(algorithm_override: dict | None) -> dict[str, torch.Tensor]:
    venv = point_venv(ConstantPrior(0.0))
    cfg = ResidualPpoConfig(**SMALL)
    tc = train_cfg(cfg, 1)
    if algorithm_override:
        tc["algorithm"].update(algorithm_override)
    import resbench.baselines.ppo.runner as rp
    orig = rp.train_cfg
    rp.train_cfg = lambda c, a: tc
    try:
        runner = make_runner(venv, cfg, 123)
    finally:
        rp.train_cfg = orig
    runner.learn(2)
    venv.close()
    assert isinstance(runner.alg, UncertaintyLossPPO) == bool(algorithm_override)
    return {k: v.clone() for k, v in chain_state(runner).items()}


def chain_state(runner) -> dict[str, torch.Tensor]:
    return {**{f"a.{k}": v for k, v in runner.alg.actor.state_dict().items()},
            **{f"c.{k}": v for k, v in runner.alg.critic.state_dict().items()}}


def test_the_subclass_with_lambda_zero_is_rsl_rl_ppo_bit_for_bit():
    """Fails if rsl_rl's PPO.update (the seam UncertaintyLossPPO overrides) changes."""
    base = _run_one_iteration(None)
    ours = _run_one_iteration({"class_name": "resbench.baselines.ppo.algorithm:UncertaintyLossPPO",
                               "uncertainty_coef": 0.0, "residual_scale": [1.0]})
    assert base.keys() == ours.keys()
    for k in base:
        assert torch.equal(base[k], ours[k]), k


def test_a_separate_critic_step_size_leaves_the_actor_on_the_kl_schedule():
    """``critic_learning_rate``: the critic's Adam group keeps its fixed step size while the
    actor's follows the KL schedule; 0 is upstream's single group."""
    venv = point_venv(ConstantPrior(0.0))
    shared = make_runner(venv, ResidualPpoConfig(**SMALL), 5)
    assert len(shared.alg.optimizer.param_groups) == 1
    cfg = ResidualPpoConfig(**{**SMALL, "learning_rate": 5e-4, "desired_kl": 1e-6},
                            critic_learning_rate=2e-3)
    runner = make_runner(venv, cfg, 5)
    assert isinstance(runner.alg, UncertaintyLossPPO)
    actor_group, critic_group = runner.alg.optimizer.param_groups
    assert {id(p) for p in actor_group["params"]} == {id(p) for p in runner.alg.actor.parameters()}
    assert {id(p) for p in critic_group["params"]} == \
        {id(p) for p in runner.alg.critic.parameters()}
    before = {k: v.clone() for k, v in runner.alg.critic.state_dict().items()}
    runner.learn(2)
    venv.close()
    assert actor_group["lr"] < 5e-4            # a tiny KL target: the schedule cut it
    assert runner.alg.learning_rate == actor_group["lr"]
    assert critic_group["lr"] == 2e-3
    assert any(not torch.equal(before[k], v) for k, v in runner.alg.critic.state_dict().items())
    with pytest.raises(ValueError, match="critic_learning_rate"):
        ResidualPpoConfig(critic_learning_rate=-1.0)


def test_the_uncertainty_loss_enlarges_the_residual_where_sigma_is_large():
    sizes = {}
    for lam in (0.0, 50.0):
        venv = point_venv(ConstantPrior(0.0))
        cfg = ResidualPpoConfig(**SMALL, uncertainty_loss_coef=lam)
        runner = make_runner(venv, cfg, 7)
        runner.learn(3)
        assert isinstance(runner.alg, UncertaintyLossPPO) == (lam > 0)
        # at the goal (the task wants no residual there) but far from the demo point x = 0
        probe = torch.tensor([[x, x, 0.5] for x in (-0.9, -0.6, 0.6, 0.9)])
        with torch.no_grad():
            mu = runner.alg.get_policy()(TensorDict({"policy": probe}, batch_size=[4]))
        sizes[lam] = float(torch.tanh(mu).abs().mean())
        venv.close()
    assert sizes[50.0] > sizes[0.0] + 0.2, sizes


def test_a_short_ppo_run_improves_the_return():
    venv = point_venv(ConstantPrior(0.0))        # a useless prior: the residual must learn
    cfg = ResidualPpoConfig(**SMALL)
    runner = make_runner(venv, cfg, 0)
    policy = ResidualPolicy(ConstantPrior(0.0), runner.alg.get_policy(), cfg.scale_vector(1),
                            LOW, HIGH)
    env = PointMass(10)
    seeds = list(range(10_000, 10_030))

    def mean_return() -> float:
        return float(np.mean([o.ret for o in evaluate(env, policy, seeds)]))

    before = mean_return()
    assert abs(policy(np.array([0.5, -0.5, 0.0]), 0)[0]) < 0.05   # starts ≈ the prior (0)
    runner.learn(10)
    after = mean_return()
    venv.close()
    # ≈ −4.8 (standing still) → ≈ −0.8 in 10 iterations; reaching the goal at full speed
    # from x0 ≈ 0 costs ≈ −0.5 per episode at best
    assert before < -3.5 and after > -1.5, (before, after)


# ----------------------------------------------------------------------------- end to end
BC = {"hidden_sizes": [32, 32], "epochs": 30, "batch_size": 64, "val_fraction": 0.2}
PPO = {"prior": {"demos": 6, "bc": BC, "relative": False}, "residual_scale": [0.1], "workers": 1,
       "envs_per_worker": 4, "num_steps_per_env": 10, "hidden_dims": [32, 32],
       "checkpoint_interval_steps": 40}
PROTOCOL = {"eval_episodes": 3, "curve_episodes": 2, "curve_every": 2}


@pytest.fixture(scope="module")
def toy(tmp_path_factory):
    mp = pytest.MonkeyPatch()
    mp.setenv("RESBENCH_CACHE", str(tmp_path_factory.mktemp("cache")))
    with toy_reach.toy_reach_registered() as spec:
        yield spec
    mp.undo()


@pytest.mark.parametrize("method", ["residual-ppo", "uncertainty-loss-ppo",
                                    "uncertainty-reward-ppo"])
def test_the_methods_run_end_to_end(toy, tmp_path, method):
    assert resolve_method(method).learns
    cell = Cell(task="toy-reach", method=method, backend="pybullet", seed=2, train_episodes=6,
                overrides={"method": PPO, "protocol": PROTOCOL})
    rec = run_cell(cell, work_dir=tmp_path, keep_policy=True)
    x = rec["extra"]
    # budget 6 episodes × 20 steps = 120 env steps; 4 envs × 10 steps = 40 per iteration
    assert (x["env_step_budget"], x["steps_per_iteration"], x["iterations"]) == (120, 40, 3)
    assert [p["train_episodes"] for p in rec["curve"]] == [0, 2, 4, 6]
    assert [p["env_steps"] for p in rec["curve"][:-1]] == [0, 40, 80]
    assert [k["env_steps"] for k in x["checkpoints"]] == [40, 80, 120]
    assert x["score_last_checkpoints"] == pytest.approx(
        np.mean([k["success_rate"] for k in x["checkpoints"]]))
    assert x["sim_time_s"] > 0 and x["learn_time_s"] > 0 and x["train_episodes_completed"] > 0
    assert (x["uncertainty_bonus_sum"] > 0) == (method == "uncertainty-reward-ppo")
    assert x["action_clip"]["env_steps"] == 120
    assert (x["action_clip"]["bonus_unclipped_sum"] >= x["uncertainty_bonus_sum"] - 1e-9)
    # the final score ran over the run's worker process; one env in turn gives the same episodes
    assert x["eval_workers"] == 1
    rc = resolve_cell(cell)
    env = make_env_factory(rc)()
    try:
        again = evaluate(env, rec["_policy"], rc.protocol_obj.eval_seeds(cell.seed))
    finally:
        env.close()
    assert [o.to_record() for o in again] == rec["episodes"]
    assert json.loads((tmp_path / "policy.json").read_text())["method"] == method
    # the saved final policy is the trained one
    load = load_entry_point(POLICY_LOADERS["residual-ppo"])
    saved, ident = load(tmp_path, None, 20)
    assert ident["class"] == "residual-ppo"
    obs = np.array([0.1, -0.1, 0.5, 0.3], np.float32)
    np.testing.assert_array_equal(saved(obs, 0), rec["_policy"](obs, 0))
    for k in x["checkpoints"]:
        load(Path(k["path"]), None, 20)
    with pytest.raises(ValueError, match="20-step episodes"):
        load(tmp_path, None, 30)


class _Stop(Exception):
    pass


def test_a_killed_run_resumes_to_the_uninterrupted_result(toy, tmp_path, monkeypatch):
    """Resume states every iteration; a run stopped after its 4th update resumes from the
    state before it and ends with the same policy, curve and checkpoints, bit for bit."""
    import resbench.baselines.ppo.method as rp
    monkeypatch.setattr(rp, "RESUME_EVERY", 1)
    cell = Cell(task="toy-reach", method="uncertainty-loss-ppo", backend="pybullet", seed=3,
                train_episodes=10, overrides={"method": PPO, "protocol": PROTOCOL})
    whole = run_cell(cell, work_dir=tmp_path / "whole")

    def stop_at_4(done, total, msg):
        if msg.startswith("env steps") and done == 4:
            raise _Stop
    with pytest.raises(_Stop):
        run_cell(cell, work_dir=tmp_path / "cut", progress=stop_at_4)
    resume = tmp_path / "cut" / "resume"
    state = json.loads((resume / "ppo_state.json").read_text())
    assert state["loop"]["iteration"] == 3
    assert [p.name for p in resume.glob("*.safetensors")] == [state["tensors_file"]]
    # killed between a new tensor file and its JSON: the previous state is still whole
    (resume / "ppo_state-0000000000000000.safetensors").write_bytes(b"half written")
    again = run_cell(cell, work_dir=tmp_path / "cut")
    assert again["extra"]["resumed_from_iteration"] == 3
    assert whole["extra"]["resumed_from_iteration"] is None
    for key in ("success_rate", "curve"):
        assert again[key] == whole[key]
    for key in ("score_last_checkpoints", "train_episodes_completed", "train_success_rate",
                "train_curve", "final_learning_rate", "final_action_std", "action_clip"):
        assert again["extra"][key] == whole["extra"][key], key
    assert [k["success_rate"] for k in again["extra"]["checkpoints"]] == \
        [k["success_rate"] for k in whole["extra"]["checkpoints"]]
    a = (tmp_path / "whole" / "policy.safetensors").read_bytes()
    b = (tmp_path / "cut" / "policy.safetensors").read_bytes()
    assert a == b
    # a state of another configuration is refused, not resumed
    other = Cell(task="toy-reach", method="uncertainty-loss-ppo", backend="pybullet", seed=4,
                 train_episodes=10, overrides={"method": PPO, "protocol": PROTOCOL})
    with pytest.raises(ValueError, match="another configuration"):
        run_cell(other, work_dir=tmp_path / "cut")


def test_vector_env_state_restores_in_flight_episodes_through_workers():
    """``TaskVecEnv.state`` / ``restore`` (worker processes): a fresh vector env restored from
    a mid-episode state steps exactly like the original from there on."""
    from toy_envs import make_toy_reach
    seeds = lambda i, k: 100 * i + k  # noqa: E731
    a = TaskVecEnv(make_toy_reach(5), 4, seeds, workers=2)
    b = TaskVecEnv(make_toy_reach(5), 4, seeds, workers=2)
    try:
        g = torch.Generator().manual_seed(0)
        for _ in range(7):                    # past some episode ends (toy episodes are short)
            a.step(torch.rand(4, a.num_actions, generator=g) * 2 - 1)
        st = json.loads(json.dumps(a.state()))
        obs = b.restore(st)
        assert torch.equal(obs["policy"], a.get_observations()["policy"])
        for _ in range(5):
            u = torch.rand(4, a.num_actions, generator=g) * 2 - 1
            oa, ra, da, _ = a.step(u)
            ob, rb, db, _ = b.step(u)
            assert torch.equal(oa["policy"], ob["policy"]) and torch.equal(ra, rb) \
                and torch.equal(da, db)
        sa, sb = a.state(), b.state()
        assert sa.pop("sim_time_s") > 0 and sb.pop("sim_time_s") > 0 and sa == sb
        assert max(sa["episodes_started"]) >= 3 and any(sa["actions"])
    finally:
        a.close()
        b.close()


def test_a_study_scores_its_checkpoints_on_the_whole_evaluation_set(toy, tmp_path):
    """``studies.score_checkpoints``: each saved checkpoint but the final one is scored on the
    seed's whole evaluation set (the final one is the record's own score), the study's table
    then averages those, resumably; a record whose checkpoint files are gone keeps the scores
    it was given, and one never scored the curve-subset score, which the table says."""
    import shutil

    from resbench import studies
    from resbench.evaluate import locate_policy, resolve_eval_cell, run_eval
    from resbench.results.records import load_record, record_path, write_json_atomic
    study = studies.Study("toy-ppo", "toy", finding="-",
                          arms=(studies.Arm("r", "toy-reach-v1", "residual-ppo", PPO),),
                          seeds=(2,), budget_steps=120)
    cell = Cell(task="toy-reach", method="residual-ppo", backend="pybullet", seed=2,
                train_episodes=6, overrides={"method": PPO})
    rec = run_cell(cell, work_dir=tmp_path / "work")
    write_json_atomic(record_path(tmp_path / "toy-ppo", cell), rec)
    t = studies.score_checkpoints(study, "pybullet", tmp_path, workers=1)
    assert t["evaluations"] == 3 and t["records_without_checkpoint_files"] == 0  # + the prior
    full = studies.load_checkpoint_scores(study, "pybullet", tmp_path)
    entry = full[f"seed2-{rec['cell']['key_hash']}-{rec['spec_hash'][:12]}"]
    cks = rec["extra"]["checkpoints"]
    assert entry["iterations"] == [k["iteration"] for k in cks] == [1, 2, 3]
    assert entry["success"][-1] == rec["success_rate"]               # the final policy's
    assert len(set(entry["eval_records"][:2])) == 2                  # one record per checkpoint
    ref = locate_policy(cks[0]["path"])            # no run provenance: named by its weights
    assert ref.default_name == f"residual-ppo-checkpoint.{ref.identity['weights_sha256'][:12]}"
    rc = resolve_eval_cell("toy-reach", "pybullet", 2, ref, None, {})
    assert len(rc.protocol_obj.eval_seeds(2)) == 50
    assert entry["success"][0] == run_eval(rc, ref)["success_rate"]
    assert entry["score"] == pytest.approx(np.mean(entry["success"]))
    # the run's frozen prior alone, on the same 50 episodes (its eval record; evaluating a saved
    # policy again was checked on the checkpoint just above)
    prior_rec = load_record(Path(entry["prior_eval_record"]))
    assert prior_rec["extra"]["policy"] == str(tmp_path / "work" / "prior")
    assert [e["seed"] for e in prior_rec["episodes"]] == list(rc.protocol_obj.eval_seeds(2))
    assert entry["prior_success"] == prior_rec["success_rate"]
    rows, notes = studies.study_table(study, "pybullet", tmp_path)
    assert rows[0]["prior_mean"] == entry["prior_success"]
    assert rows[0]["per_seed"] == pytest.approx([entry["score"]])
    assert rows[0]["score_on_full_set"] == 1 and notes == []
    assert studies.score_checkpoints(study, "pybullet", tmp_path, workers=1)["evaluations"] == 0
    shutil.rmtree(Path(cks[0]["path"]))          # a new checkout: the scores stay
    t = studies.score_checkpoints(study, "pybullet", tmp_path, workers=1)
    assert (t["records_without_checkpoint_files"], t["kept_scores_without_checkpoint_files"],
            t["evaluations"]) == (0, 1, 0)
    assert studies.load_checkpoint_scores(study, "pybullet", tmp_path) == full
    rows, notes = studies.study_table(study, "pybullet", tmp_path)
    assert rows[0]["per_seed"] == pytest.approx([entry["score"]]) and notes == []
    rec["created"] = "2099-01-01T00:00:00Z"      # another run of the same cell: not its scores
    write_json_atomic(record_path(tmp_path / "toy-ppo", cell), rec)
    t = studies.score_checkpoints(study, "pybullet", tmp_path, workers=1)
    assert (t["records_without_checkpoint_files"], t["kept_scores_without_checkpoint_files"]) \
        == (1, 0)
    rows, notes = studies.study_table(study, "pybullet", tmp_path)
    assert rows[0]["per_seed"] == pytest.approx([rec["extra"]["score_last_checkpoints"]])
    assert "1 of 1 runs scored on the 10-episode curve subset" in notes[0]


def test_train_curve_splits_the_training_episodes_by_iteration():
    from resbench.baselines.ppo.method import train_curve
    eps = [{"iteration": it, "success": ok, "return": r}
           for it, ok, r in ((0, False, 1.0), (1, True, 3.0), (1, False, 2.0), (3, True, 5.0))]
    out = train_curve(eps, n_iter=4, per_iter=10, parts=2)        # iterations 0-1 | 2-3
    assert out == [{"env_steps": 20, "episodes": 3, "success_rate": 1 / 3, "mean_return": 2.0},
                   {"env_steps": 40, "episodes": 1, "success_rate": 1.0, "mean_return": 5.0}]
    assert train_curve([], 4, 10, parts=2)[0]["success_rate"] is None


def test_checkpoint_targets_before_the_start_are_left_out_not_scored_at_step_0():
    """The study's 200k budget: checkpoints at 160k / 180k / 200k (512 steps an iteration); a
    30k run with 20k intervals has targets 30k, 10k and −10k: two checkpoints, not the
    untrained policy as a third (which the 30k records of ``results/uncertainty_30k`` averaged
    in); targets in one iteration count once."""
    assert checkpoint_iterations(199_680, 20_000, 3, 512, 390) == [311, 350, 390]
    assert checkpoint_iterations(30_000, 20_000, 3, 512, 58) == [19, 58]
    assert checkpoint_iterations(120, 80, 3, 40, 3) == [1, 3]
    assert checkpoint_iterations(120, 10, 3, 40, 3) == [2, 3]


def test_the_arms_of_a_seed_are_paired_and_their_records_show_it(toy, tmp_path):
    """The paired design of the uncertainty study, from the records: within a seed the three
    arms start from the same prior, the same initial actor and critic and the same training
    resets (``extra.pairing``); another seed differs in the residual's initialisation and the
    resets, and another prior in the prior's digest."""
    def pairing(method, seed, prior=PPO["prior"]):
        cell = Cell(task="toy-reach", method=method, backend="pybullet", seed=seed,
                    train_episodes=4, overrides={"method": {**PPO, "prior": prior},
                                                 "protocol": PROTOCOL})
        return run_cell(cell, work_dir=tmp_path / f"{method}-{seed}-{prior['demos']}")[
            "extra"]["pairing"]
    arms = [pairing(m, 2) for m in ("residual-ppo", "uncertainty-loss-ppo",
                                    "uncertainty-reward-ppo")]
    assert set(arms[0]) == {"prior", "residual_init", "critic_init", "train_resets"}
    assert arms[1] == arms[0] and arms[2] == arms[0]
    other_seed = pairing("residual-ppo", 3)
    assert all(other_seed[k] != arms[0][k] for k in arms[0])
    other_prior = pairing("residual-ppo", 2, {**PPO["prior"], "demos": 5})
    assert other_prior["prior"] != arms[0]["prior"]
    assert {k: v for k, v in other_prior.items() if k != "prior"} == \
        {k: v for k, v in arms[0].items() if k != "prior"}


def test_the_residual_warmup_ramps_the_scale_in_training_and_in_the_saved_checkpoints(
        toy, tmp_path):
    """``residual_warmup_steps`` (Policy Decorator's progressive schedule made on-policy): with
    c = 0.1 and N = 80 env steps at 40 env steps an iteration, iteration k runs at
    c · min(1, 40 k / 80); the checkpoints after iterations 1, 2, 3 keep 0.05, 0.1, 0.1, and
    the training envs' residual is cut to half in the first scored iteration."""
    import resbench.baselines.residual.bc_composition as bc
    seen = []
    step = bc.ResidualVecEnv.step

    def spy(self, actions):
        seen.append(float(self.scale[0]))
        return step(self, actions)
    cell = Cell(task="toy-reach", method="residual-ppo", backend="pybullet", seed=2,
                train_episodes=6, overrides={"method": {**PPO, "residual_warmup_steps": 80},
                                             "protocol": PROTOCOL})
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(bc.ResidualVecEnv, "step", spy)
        rec = run_cell(cell, work_dir=tmp_path)
    # 3 iterations × 10 steps of the 4 envs: the scale of each rollout step
    assert seen == pytest.approx([0.0] * 10 + [0.05] * 10 + [0.1] * 10)
    saved = [json.loads((Path(k["path"]) / "policy.json").read_text())["residual_scale"]
             for k in rec["extra"]["checkpoints"]]
    assert [k["iteration"] for k in rec["extra"]["checkpoints"]] == [1, 2, 3]
    assert saved == [pytest.approx([0.05] * 2), pytest.approx([0.1] * 2),
                     pytest.approx([0.1] * 2)]                    # the toy's 2 joints
    with pytest.raises(ValueError, match="residual_warmup_steps must be an integer >= 0"):
        ResidualPpoConfig(residual_warmup_steps=-1)
    assert ResidualPpoConfig().residual_gain(0, 512) == 1.0        # off by default
