"""Residual SAC: determinism, checkpoint/resume, the SMDP buffer, the registry (fake env)."""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest
import torch
from safetensors.torch import load_file

from resbench.baselines.methods import resolve_method
from resbench.baselines.priors.promp import ProMPConfig
from resbench.baselines.sac.algorithm import build_model
from resbench.baselines.sac.buffers import SmdpReplayBuffer
from resbench.baselines.sac.checkpoint import CHECKPOINT_JSON, checkpoint_tensors
from resbench.baselines.sac.config import SacConfig
from resbench.baselines.sac.method import ResidualSacMethod

from resbench.baselines.base import evaluate
from test_residual import fake_context


def final_eval(trained, ctx):
    """The runner's part: the trained policy on the evaluation seeds (here the curve subset)."""
    env = ctx.make_env()
    return [o.to_record() for o in evaluate(env, trained.policy, ctx.curve_seeds)]


def tiny_config(**changes) -> SacConfig:
    base = dict(gate="distance", gate_radius=0.08, learning_starts=20, batch_size=32,
                net_arch=(32, 32), buffer_size=5000,
                promp=ProMPConfig(n_basis=8))
    base.update(changes)
    return SacConfig(**base)


_tiny_config = tiny_config


class Interrupted(Exception):
    pass


def test_same_seed_gives_the_same_record():
    ctx = fake_context(4, seed=3)
    a = ResidualSacMethod(tiny_config()).train(ctx)
    b = ResidualSacMethod(tiny_config()).train(fake_context(4, seed=3))
    assert a.curve == b.curve
    assert final_eval(a, ctx) == final_eval(b, ctx)
    times = a.extra.pop("time_split_s"), b.extra.pop("time_split_s")
    assert a.extra == b.extra                       # all but the wall times
    assert all(t["gradient"] > 0 and t["sim"] > 0 for t in times)
    # Curve points below the budget only; the runner scores the budget on the full set.
    assert [p["train_episodes"] for p in a.curve] == [0, 2]
    assert a.extra["gradient_steps"] > 0, "the run must have trained for the test to mean much"
    c = ResidualSacMethod(tiny_config()).train(fake_context(4, seed=4))
    assert c.curve != a.curve


def test_training_resets_come_from_the_training_stream_only():
    ctx = fake_context(3, seed=2)
    assert not set(ctx.train_seeds) & set(ctx.curve_seeds)
    from resbench.protocol import EVAL, TRAIN, episode_seed
    assert ctx.train_seeds == [episode_seed(TRAIN, 2, i) for i in range(3)]
    assert ctx.curve_seeds == [episode_seed(EVAL, 2, i) for i in range(3)]


@pytest.mark.parametrize("changes", [{}, {"test_actor": "best-window", "select_window": 2}])
def test_resume_after_an_interruption_gives_the_uninterrupted_curve(tmp_path, changes):
    """Also with a tested actor that is a copy (``best-window``): the tracked copies are part of
    the checkpoint (the last assertion compares every tensor, theirs included)."""
    def tiny_config(**more):
        return _tiny_config(**changes, **more)
    ctx = fake_context(6, seed=1, work_dir=tmp_path / "a")
    full = ResidualSacMethod(tiny_config()).train(ctx)

    def crash_at_5(done, total, msg):
        if done == 5:
            raise Interrupted

    work = tmp_path / "b"
    with pytest.raises(Interrupted):
        ResidualSacMethod(tiny_config()).train(fake_context(6, seed=1, work_dir=work,
                                                            progress=crash_at_5))
    meta = json.loads((work / CHECKPOINT_JSON).read_text())
    assert meta["counters"]["episodes"] == 4          # the last checkpoint (curve point at 4)
    assert [p.name for p in work.glob("*.safetensors") if p.name.startswith("residual_sac")] \
        == [meta["tensors_file"]]                     # the earlier checkpoints' files are gone
    # killed between a new tensor file and its JSON: the committed checkpoint is still whole
    (work / "residual_sac-0000000000000000.safetensors").write_bytes(b"half written")
    resumed = ResidualSacMethod(tiny_config()).train(fake_context(6, seed=1, work_dir=work))
    assert resumed.extra["resumed_from_episode"] == 4
    assert resumed.curve == full.curve
    assert final_eval(resumed, ctx) == final_eval(full, ctx)
    for key in ("decisions", "base_steps", "gradient_steps"):
        assert resumed.extra[key] == full.extra[key]
    # identical weights at the end, too
    wa = load_file(str(checkpoint_tensors(tmp_path / "a")))
    wb = load_file(str(checkpoint_tensors(work)))
    assert wa.keys() == wb.keys() and all(torch.equal(wa[k], wb[k]) for k in wa)
    assert any(k.startswith("select.ema.") for k in wa)
    assert any(k.startswith("select.best.") for k in wa)
    assert resumed.extra["test_actor"] == full.extra["test_actor"]


def test_checkpoint_is_safetensors_and_json_and_guards_its_config(tmp_path):
    cfg = tiny_config(learning_starts=5)
    ResidualSacMethod(cfg).train(fake_context(2, seed=0, work_dir=tmp_path))
    tensors = load_file(str(checkpoint_tensors(tmp_path)))
    assert any(k.startswith("policy.actor.") for k in tensors)
    assert any(k.startswith("policy.critic_target.") for k in tensors)
    assert any(k.startswith("optim.critic.") for k in tensors)
    assert tensors["buffer.observations"].shape[0] > 0
    meta = json.loads((tmp_path / CHECKPOINT_JSON).read_text())
    assert set(meta["rng"]) == {"numpy_global", "python", "torch", "explore"}
    # a completed run resumes to the same result without training again
    again = ResidualSacMethod(cfg).train(fake_context(2, seed=0, work_dir=tmp_path))
    assert again.extra["resumed_from_episode"] == 2 and len(again.curve) == 1
    assert again.extra["gradient_steps"] == meta["counters"]["updates"]   # no training again
    with pytest.raises(ValueError, match="another configuration"):
        ResidualSacMethod(tiny_config(learning_starts=5, gamma=0.8)).train(
            fake_context(2, seed=0, work_dir=tmp_path))
    checkpoint_tensors(tmp_path).write_bytes(b"damaged")
    with pytest.raises(ValueError, match="does not match residual_sac.json"):
        ResidualSacMethod(cfg).train(fake_context(2, seed=0, work_dir=tmp_path))
    checkpoint_tensors(tmp_path).unlink()
    with pytest.raises(ValueError, match="named by residual_sac.json, is unreadable"):
        ResidualSacMethod(cfg).train(fake_context(2, seed=0, work_dir=tmp_path))


def test_smdp_buffer_returns_per_transition_discounts():
    obs_space = gym.spaces.Box(-np.inf, np.inf, (2,), np.float32)
    act_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)
    buf = SmdpReplayBuffer(10, obs_space, act_space, device="cpu",
                           handle_timeout_termination=False)
    for k in (1, 3):
        buf.add(np.full((1, 2), k), np.full((1, 2), k), np.zeros((1, 1)), np.array([float(k)]),
                np.array([False]), [{"discount": 0.9 ** k}])
    np.random.seed(0)
    s = buf.sample(64)
    expected = np.where(s.rewards.numpy() == 1.0, 0.9, 0.9 ** 3)
    np.testing.assert_allclose(s.discounts.numpy(), expected, rtol=1e-6)
    assert set(np.unique(s.rewards.numpy())) == {1.0, 3.0}


def test_n_step_transitions_chain_the_smdp_rewards_and_discounts():
    """Decisions with rewards R_j and discounts d_j = γ^{k_j} (k = 1, 3, 2, 1 base steps):
    3-step transitions, by hand."""
    from resbench.baselines.sac.buffers import n_step_transitions
    g = 0.9
    R, d = [1.0, 2.0, 4.0, 8.0], [g, g ** 3, g ** 2, g]
    pending, out = [], []
    for j in range(4):
        pending.append((np.array([j]), np.array([10 + j]), R[j], d[j]))
        out += n_step_transitions(pending, np.array([j + 1]), j == 3, 3)
    assert [int(t[0][0]) for t in out] == [0, 1, 2, 3] and pending == []
    ret0 = 1.0 + g * 2.0 + g ** 4 * 4.0                        # decisions 0, 1, 2
    assert out[0][2] == pytest.approx(ret0) and out[0][5] == pytest.approx(g ** 6)
    assert int(out[0][3][0]) == 3 and out[0][4] is False       # s_3, not the end
    ret1 = 2.0 + g ** 3 * 4.0 + g ** 5 * 8.0                   # decisions 1, 2, 3 (the end)
    assert out[1][2] == pytest.approx(ret1) and out[1][4] is True and int(out[1][3][0]) == 4
    assert out[2][2] == pytest.approx(4.0 + g ** 2 * 8.0) and out[2][4] is True
    assert out[3][2] == 8.0 and out[3][5] == pytest.approx(g) and out[3][4] is True
    # n = 1 is the one-decision transition, the same numbers
    one = n_step_transitions([(np.array([0]), np.array([1]), 2.5, g ** 2)], np.array([1]),
                             False, 1)
    assert one[0][2] == 2.5 and one[0][5] == g ** 2 and one[0][4] is False


def test_registered_methods_pick_their_gate():
    for name, gate in (("residual-always", "always"), ("residual-distance-gate", "distance"),
                       ("residual-variance-gate", "variance")):
        spec = resolve_method(name)
        method = spec.build()
        assert isinstance(method, ResidualSacMethod) and method.config.gate == gate
        assert spec.learns


def test_config_rejects_nonsense():
    with pytest.raises(ValueError, match="batch_size"):
        SacConfig(batch_size=0)
    assert SacConfig(ent_coef=0.2).sb3_ent_coef == "auto_0.2"
    assert SacConfig(ent_coef=0.2, learn_ent_coef=False).sb3_ent_coef == 0.2
    with pytest.raises(ValueError, match="target_entropy_per_dim"):
        SacConfig(target_entropy_per_dim=float("nan"))
    with pytest.raises(ValueError, match="test_actor must be one of last, ema, best-window"):
        SacConfig(test_actor="best")
    with pytest.raises(ValueError, match="ema_tau"):
        SacConfig(ema_tau=0.0)
    with pytest.raises(ValueError, match="select_window"):
        SacConfig(select_window=0)


@pytest.mark.parametrize("per_dim", [-1.0, -2.5])
@pytest.mark.parametrize("axes, dim", [("pose", 6), ("position", 3), ("lateral", 2)])
def test_the_entropy_target_reaches_sb3_per_action_dimension(per_dim, axes, dim):
    model = build_model(SacConfig(target_entropy_per_dim=per_dim, residual_axes=axes), 0)
    assert model.action_space.shape == (dim,)
    assert model.target_entropy == dim * per_dim


def test_learning_raises_the_return_on_the_fake_plant():
    """40 short episodes of residual SAC on the fake plant (13 mm bias) must raise the
    evaluation return: SAC optimises the return, which on this plant rewards reaching the goal
    early as much as ending on it. Scored with the actor's mean action: over seeds 0–4 the
    return rose in four of five (0.49–0.75 → 0.62–1.08; seed 4 fell, 0.68 → 0.62); this
    deterministic run (seed 0) goes 0.61 → 0.74. (With sampled test actions, the default of the
    benchmark's methods, the same runs rose on seeds 1–3 only, by 0.01–0.12: on this smooth
    plant the draws' noise costs return that the block's rim does not reward.) These numbers are
    of the discount 0.99 and the last actor, the defaults when they were measured, so the test
    names both."""
    ctx = fake_context(40, seed=0, curve_every=20, curve_episodes=5)
    r = ResidualSacMethod(tiny_config(gate="always", gradient_steps=2, test_policy="mean",
                                      gamma=0.99, test_actor="last")).train(ctx)
    first = r.curve[0]["mean_return"]
    last = ctx.curve_point(ctx.make_env(), r.policy, 40)["mean_return"]
    assert last > first + 0.1, (r.curve, last)


def test_gate_none_gives_no_transitions_and_the_nominal():
    ctx = fake_context(2, seed=0, curve_every=1)
    r = ResidualSacMethod(tiny_config(gate="none")).train(ctx)
    assert r.extra["decisions"] == 0 and r.extra["no_decision_episodes"] == 2
    assert r.extra["gradient_steps"] == 0
    final = ctx.curve_point(ctx.make_env(), r.policy, 2)
    assert len({p["mean_return"] for p in [*r.curve, final]}) == 1  # nothing changed the policy


def test_the_incremental_residual_trains_and_its_saved_policy_replays(tmp_path):
    """``residual_mode = "incremental"`` end to end: training, the final evaluation and
    ``load_policy`` apply the same accumulated residual; the mode needs u_{t-1}."""
    from resbench.baselines.sac.checkpoint import load_policy
    cfg = tiny_config(learning_starts=5, residual_mode="incremental", residual_increment=0.2)
    assert cfg.increment == 0.2 and tiny_config().increment is None
    ctx = fake_context(3, seed=0, work_dir=tmp_path)
    trained = ResidualSacMethod(cfg).train(ctx)
    assert trained.extra["gradient_steps"] > 0
    policy, _ = load_policy(tmp_path, ctx.demos, ctx.max_episode_steps)
    again = [o.to_record() for o in evaluate(ctx.make_env(), policy, ctx.curve_seeds)]
    assert again == final_eval(trained, ctx)
    absolute = ResidualSacMethod(tiny_config(learning_starts=5)).train(
        fake_context(3, seed=0, work_dir=tmp_path / "abs"))
    assert final_eval(absolute, ctx) != again             # the mode changes what is applied
    with pytest.raises(ValueError, match="last_action_feature"):
        tiny_config(residual_mode="incremental", last_action_feature=False)
    with pytest.raises(ValueError, match="residual_increment"):
        tiny_config(residual_increment=1.5)


def test_load_policy_rebuilds_the_trained_policy_from_its_checkpoint(tmp_path):
    from resbench.baselines.sac.checkpoint import load_policy
    ctx = fake_context(3, seed=0, work_dir=tmp_path)
    trained = ResidualSacMethod(tiny_config(learning_starts=5)).train(ctx)
    assert trained.checkpoint == tmp_path and trained.extra["gradient_steps"] > 0
    policy, ident = load_policy(tmp_path, ctx.demos, ctx.max_episode_steps)
    again = [o.to_record() for o in evaluate(ctx.make_env(), policy, ctx.curve_seeds)]
    assert again == final_eval(trained, ctx)
    assert ident["class"] == "residual-sac" and ident["seed"] == 0
    # The saved policy alone is enough: the training state can go.
    checkpoint_tensors(tmp_path).unlink()
    (tmp_path / CHECKPOINT_JSON).unlink()
    policy, _ = load_policy(tmp_path, ctx.demos, ctx.max_episode_steps)
    assert [o.to_record() for o in evaluate(ctx.make_env(), policy, ctx.curve_seeds)] == again
    with pytest.raises(ValueError, match="20-step episodes; the evaluation task has 21"):
        load_policy(tmp_path, ctx.demos, 21)
    (tmp_path / "policy.safetensors").write_bytes(b"not the tensors")
    with pytest.raises(ValueError, match="no readable residual-SAC policy"):
        load_policy(tmp_path, ctx.demos, ctx.max_episode_steps)


def test_regularized_critics_are_built_trained_and_resumed(tmp_path):
    """DroQ-style critics: each hidden layer Linear → Dropout → LayerNorm → ReLU, n critics;
    they train, and a resumed run gives the uninterrupted curve (dropout draws from torch's
    generator, which the checkpoint restores)."""
    cfg = tiny_config(critic_dropout=0.01, critic_layer_norm=True, n_critics=3,
                      gradient_steps=4)
    model = build_model(cfg, 0)
    kinds = [type(m).__name__ for m in model.critic.qf0]
    assert kinds == ["Linear", "Dropout", "LayerNorm", "ReLU"] * 2 + ["Linear"]
    assert len(model.critic.q_networks) == 3 and hasattr(model.critic, "qf2")
    plain = build_model(tiny_config(), 0)
    assert [type(m).__name__ for m in plain.critic.qf0] == ["Linear", "ReLU"] * 2 + ["Linear"]

    full = ResidualSacMethod(cfg).train(fake_context(6, seed=1, work_dir=tmp_path / "a"))
    assert full.extra["gradient_steps"] > 0

    def crash_at_5(done, total, msg):
        if done == 5:
            raise Interrupted

    with pytest.raises(Interrupted):
        ResidualSacMethod(cfg).train(fake_context(6, seed=1, work_dir=tmp_path / "b",
                                                  progress=crash_at_5))
    resumed = ResidualSacMethod(cfg).train(fake_context(6, seed=1, work_dir=tmp_path / "b"))
    assert resumed.extra["resumed_from_episode"] == 4
    assert resumed.curve == full.curve
    with pytest.raises(ValueError, match="critic_dropout"):
        SacConfig(critic_dropout=1.0)


def test_critic_burn_in_holds_the_actor_and_alpha_while_the_critics_learn():
    """``actor_burn_in``: through the burn-in SB3's update moves the critics only; the actor's
    weights, its Adam state and α are put back exactly; after it the actor learns."""
    from resbench.baselines.sac.algorithm import actor_held
    model = _filled_model()
    model.train(gradient_steps=2, batch_size=32)      # the Adam states exist before the burn-in
    actor = {k: v.clone() for k, v in model.actor.state_dict().items()}
    critic = {k: v.clone() for k, v in model.critic.state_dict().items()}
    adam = model.actor.optimizer.state_dict()["state"][0]["exp_avg"].clone()
    alpha = model.log_ent_coef.detach().clone()
    with actor_held(model):
        model.train(gradient_steps=3, batch_size=32)
    assert all(torch.equal(v, actor[k]) for k, v in model.actor.state_dict().items())
    assert torch.equal(model.actor.optimizer.state_dict()["state"][0]["exp_avg"], adam)
    assert torch.equal(model.log_ent_coef.detach(), alpha)
    assert any(not torch.equal(v, critic[k]) for k, v in model.critic.state_dict().items())
    model.train(gradient_steps=1, batch_size=32)
    assert any(not torch.equal(v, actor[k]) for k, v in model.actor.state_dict().items())


def test_a_run_with_burn_in_trains_the_actor_only_after_it():
    """End to end on the fake plant: a burn-in as long as the run leaves the deterministic
    policy the initial one (every curve point equals a run with no updates at all), a shorter
    one does not."""
    ctx = fake_context(4, seed=0)
    frozen = ResidualSacMethod(tiny_config(actor_burn_in=10_000)).train(ctx)
    untrained = ResidualSacMethod(tiny_config(learning_starts=10_000)).train(
        fake_context(4, seed=0))
    assert frozen.extra["gradient_steps"] > 0 and untrained.extra["gradient_steps"] == 0
    assert final_eval(frozen, ctx) == final_eval(untrained, ctx)
    short = ResidualSacMethod(tiny_config(actor_burn_in=10)).train(fake_context(4, seed=0))
    assert short.extra["decisions"] > 20 + 10
    assert final_eval(short, ctx) != final_eval(untrained, ctx)
    with pytest.raises(ValueError, match="actor_burn_in"):
        SacConfig(actor_burn_in=-1)


def test_the_sampled_test_policy_draws_from_the_actors_gaussian_reproducibly():
    """``sampled_actor``: atanh of its draws has the actor's μ and σ (SB3's
    ``get_action_dist_params``); the same seed and first observation give the same draws."""
    from resbench.baselines.sac.actors import sampled_actor
    model = build_model(tiny_config(init_log_std=-1.0, init_mean_scale=1.0), 0)
    f = np.linspace(-1, 1, 33).astype(np.float32)
    with torch.no_grad():
        mean, log_std, _ = model.actor.get_action_dist_params(torch.as_tensor(f[None]))
    mu, sigma = mean.numpy()[0], np.exp(log_std.numpy()[0])
    actor, reseed = sampled_actor(model, seed=7)
    reseed(np.zeros(5))
    x = np.arctanh(np.clip([actor(f) for _ in range(4000)], -1 + 1e-7, 1 - 1e-7))
    assert np.allclose(x.mean(0), mu, atol=4 * sigma.max() / np.sqrt(4000) + 1e-6)
    assert np.allclose(x.std(0), sigma, rtol=0.06)
    reseed(np.ones(5))
    a = [actor(f) for _ in range(3)]
    reseed(np.zeros(5))
    b = [actor(f) for _ in range(3)]
    reseed(np.ones(5))
    assert np.array_equal(a, [actor(f) for _ in range(3)]) and not np.array_equal(a, b)


def test_the_sampled_test_policy_is_a_seeded_function_of_each_episode(tmp_path):
    """``test_policy = "sample"`` end to end on the fake plant: training is the same as with
    ``mean`` (its counters agree; the curves do not, they evaluate the test policy), episodes
    evaluated in another order give the same outcomes, the saved policy replays them, and they
    differ from the mean's."""
    from resbench.baselines.sac.checkpoint import load_policy
    ctx = fake_context(3, seed=0, work_dir=tmp_path)
    sampled = ResidualSacMethod(tiny_config(learning_starts=5)).train(ctx)    # the default
    assert SacConfig().test_policy == "sample" and SacConfig().test_actor == "ema"
    mean = ResidualSacMethod(tiny_config(learning_starts=5, test_policy="mean")).train(
        fake_context(3, seed=0))
    for key in ("decisions", "gradient_steps", "train_successes"):
        assert sampled.extra[key] == mean.extra[key]
    env = ctx.make_env()
    seeds = ctx.curve_seeds
    def outcomes(policy, order):
        return {o.seed: {k: v for k, v in o.to_record().items() if k != "index"}
                for o in evaluate(env, policy, order)}
    forward = outcomes(sampled.policy, seeds)
    assert outcomes(sampled.policy, seeds[::-1]) == forward
    policy, _ = load_policy(tmp_path, ctx.demos, ctx.max_episode_steps)
    assert outcomes(policy, seeds) == forward
    assert outcomes(mean.policy, seeds) != forward
    with pytest.raises(ValueError, match="test_policy"):
        SacConfig(test_policy="median")


def test_a_policy_saved_before_the_test_policy_field_loads_with_the_mean_action(tmp_path):
    """``policy.json`` files written before ``test_policy`` and ``test_actor`` existed lack them;
    those policies were scored with the mean action of the last actor, and ``load_policy`` keeps
    that (not today's defaults)."""
    from resbench.baselines.sac.checkpoint import load_policy
    ctx = fake_context(3, seed=0, work_dir=tmp_path)
    trained = ResidualSacMethod(tiny_config(learning_starts=5, test_policy="mean",
                                            test_actor="last")).train(ctx)
    meta = json.loads((tmp_path / "policy.json").read_text())
    del meta["config"]["test_policy"], meta["config"]["test_actor"]
    (tmp_path / "policy.json").write_text(json.dumps(meta))
    policy, _ = load_policy(tmp_path, ctx.demos, ctx.max_episode_steps)
    assert [o.to_record() for o in evaluate(ctx.make_env(), policy, ctx.curve_seeds)] == \
        final_eval(trained, ctx)


def _filled_model(seed: int = 0):
    model = build_model(tiny_config(), seed)
    rng = np.random.default_rng(seed)
    dim = model.action_space.shape[0]
    for _ in range(64):
        o = rng.normal(size=(1, 33)).astype(np.float32)
        model.replay_buffer.add(o, o + 0.1, rng.uniform(-1, 1, (1, dim)).astype(np.float32),
                                np.array([rng.normal()]), np.array([0.0]), [{"discount": 0.99}])
    return model


def test_the_actors_loss_leaves_the_critics_weights_without_gradient():
    """``ActorLossCritic``: with actions that require gradient (the actor's loss) the critics
    pass gradient to the actions only; with the buffer's actions (the critics' loss) their
    weights get it as in SB3."""
    model = _filled_model()
    obs, dim = torch.zeros(4, 33), model.action_space.shape[0]
    acts = torch.zeros(4, dim, requires_grad=True)
    sum(q.sum() for q in model.critic(obs, acts)).backward()
    assert acts.grad is not None and acts.grad.abs().sum() > 0
    assert all(p.grad is None for p in model.critic.parameters())
    assert all(p.requires_grad for p in model.critic.parameters())     # put back
    sum(q.sum() for q in model.critic(obs, torch.zeros(4, dim))).backward()
    assert all(p.grad is not None for p in model.critic.parameters())


def test_the_faster_update_is_sb3s_update_bit_for_bit():
    """The critic that skips the unused weight gradients and Adam's ``foreach`` step give the
    very bits of SB3's own critic and per-parameter Adam: initial weights, then 30 updates."""
    from stable_baselines3.common.policies import ContinuousCritic
    from stable_baselines3.sac.policies import SACPolicy

    from resbench.baselines.sac.algorithm import ActorLossCritic, RegularizedSacPolicy
    from sac_reference import sb3_own_update
    spaces = (gym.spaces.Box(-np.inf, np.inf, (33,), np.float32),
              gym.spaces.Box(-1.0, 1.0, (6,), np.float32))
    built = []
    for cls in (SACPolicy, RegularizedSacPolicy):
        torch.manual_seed(0)
        built.append(cls(*spaces, lr_schedule=lambda _: 3e-4, net_arch=[32, 32]).state_dict())
    assert built[0].keys() == built[1].keys()
    assert all(torch.equal(built[0][k], built[1][k]) for k in built[0])

    fast = _filled_model()
    assert type(fast.critic) is ActorLossCritic
    assert all(g["foreach"] for o in (fast.actor.optimizer, fast.critic.optimizer)
               for g in o.param_groups)
    fast.train(gradient_steps=30, batch_size=32)
    plain = _filled_model()
    with sb3_own_update(plain):
        assert ActorLossCritic.forward is ContinuousCritic.forward
        assert not any(g["foreach"] for o in (plain.actor.optimizer, plain.critic.optimizer)
                       for g in o.param_groups)
        plain.train(gradient_steps=30, batch_size=32)
    assert ActorLossCritic.forward is not ContinuousCritic.forward          # put back
    assert all(g["foreach"] for g in plain.critic.optimizer.param_groups)
    a, b = fast.policy.state_dict(), plain.policy.state_dict()
    assert any(not torch.equal(a[k], built[1][k]) for k in built[1] if k in a)   # it trained
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert torch.equal(fast.log_ent_coef.detach(), plain.log_ent_coef.detach())


def _set_actor(model, value: float) -> None:
    with torch.no_grad():
        for p in model.actor.parameters():
            p.fill_(value)


def test_the_tracked_test_actors_are_the_weight_average_and_the_best_window():
    """``ActorSelection`` against a hand computation: the average moves by τ' = 1 − (1 − τ)^k
    after k gradient steps; the best window is the latest of the windows with the most
    successes, and its actor is the actor at that window's end."""
    from resbench.baselines.sac.actors import ActorSelection
    model = build_model(tiny_config(), 0)
    start = [p.detach().clone() for p in model.actor.parameters()]
    sel = ActorSelection(model, tau=0.1, window=2)
    _set_actor(model, 1.0)
    sel.after_update(1)
    _set_actor(model, 2.0)
    sel.after_update(2)
    for avg, p0 in zip(sel.ema.parameters(), start):
        e1 = p0 + 0.1 * (1.0 - p0)
        assert torch.allclose(avg, e1 + 0.19 * (2.0 - e1), atol=1e-6)
    assert all(not p.requires_grad for p in sel.ema.parameters())
    for episode, success in enumerate([1, 0, 1, 1, 0, 1], start=1):
        _set_actor(model, float(episode))       # the actor at the end of this episode
        sel.after_episode(bool(success), episode)
    # windows of 2 end at episodes 2..6 with rates .5, .5, 1, .5, .5
    assert (sel.best_rate, sel.best_episode) == (1.0, 4)
    assert all(torch.all(p == 4.0) for p in sel.best.parameters())
    assert all(torch.all(p == 6.0) for p in sel.actor("last").parameters())


def test_training_is_the_same_whichever_actor_is_tested_and_each_is_saved(tmp_path):
    """``test_actor`` changes only what is evaluated: the training bits (every tensor of the
    model, the counters) are the same for the three; each run saves all three candidates and
    its tested one as ``policy.safetensors``, which ``load_policy`` replays."""
    from resbench.baselines.sac.checkpoint import actor_file, load_policy
    runs = {}
    for name in ("last", "ema", "best-window"):
        ctx = fake_context(4, seed=2, work_dir=tmp_path / name)
        runs[name] = (ctx, ResidualSacMethod(tiny_config(learning_starts=5, test_actor=name,
                                                         select_window=2)).train(ctx))
    def model_tensors(name):
        t = load_file(str(checkpoint_tensors(tmp_path / name)))
        return {k: v for k, v in t.items() if k.startswith("policy.")}
    ref = model_tensors("last")
    for name, (ctx, trained) in runs.items():
        t = model_tensors(name)
        assert t.keys() == ref.keys() and all(torch.equal(t[k], ref[k]) for k in t)
        for key in ("decisions", "gradient_steps", "train_successes"):
            assert trained.extra[key] == runs["last"][1].extra[key]
        saved = load_file(str(tmp_path / name / "policy.safetensors"))
        chosen = load_file(str(tmp_path / name / actor_file(name)))
        assert saved.keys() == chosen.keys() and all(torch.equal(saved[k], chosen[k])
                                                      for k in saved)
        policy, _ = load_policy(tmp_path / name, ctx.demos, ctx.max_episode_steps)
        assert [o.to_record() for o in evaluate(ctx.make_env(), policy, ctx.curve_seeds)] == \
            final_eval(trained, ctx)
    assert runs["last"][1].extra["gradient_steps"] > 0
    last = load_file(str(tmp_path / "last" / actor_file("last")))
    ema = load_file(str(tmp_path / "last" / actor_file("ema")))
    assert any(not torch.equal(last[k], ema[k]) for k in last), "the average must lag the actor"
    assert runs["best-window"][1].extra["test_actor"]["best_window_episode"] >= 2


def test_the_mean_action_of_a_tracked_actor_is_sb3s_predict_of_its_weights(tmp_path):
    """``test_policy = "mean"`` with a tracked actor is SB3's ``predict`` of that copy;
    ``load_policy`` puts the saved weights into the model's actor and predicts with it. The two
    must give the same episodes, bit for bit."""
    from resbench.baselines.sac.checkpoint import load_policy
    ctx = fake_context(4, seed=5, work_dir=tmp_path)
    trained = ResidualSacMethod(tiny_config(learning_starts=5, test_policy="mean",
                                            test_actor="ema")).train(ctx)
    assert trained.extra["gradient_steps"] > 0
    policy, _ = load_policy(tmp_path, ctx.demos, ctx.max_episode_steps)
    assert [o.to_record() for o in evaluate(ctx.make_env(), policy, ctx.curve_seeds)] == \
        final_eval(trained, ctx)


@pytest.mark.parametrize("axes", ["position", "lateral"])
def test_the_residual_acts_on_its_axes_only_and_its_saved_policy_replays(tmp_path, axes):
    """``residual_axes``: the learner's action has as many dimensions as the axes; every
    set-point the trained policy sends differs from the ProMP's nominal (the ``none`` gate's
    set-points on the same episodes) only in those components, and ``load_policy`` replays it."""
    from resbench.baselines.sac.checkpoint import load_policy
    from resbench.baselines.sac.config import RESIDUAL_AXES, embed_action
    from test_residual import FakeInsertionEnv
    assert embed_action(np.array([0.5, -1.0]), (0, 1)).tolist() == [0.5, -1.0, 0, 0, 0, 0]
    a = np.arange(6.0)
    assert embed_action(a, RESIDUAL_AXES["pose"]) is a
    cfg = tiny_config(learning_starts=5, residual_axes=axes)
    model = build_model(cfg, 0)
    assert model.action_space.shape == (len(RESIDUAL_AXES[axes]),)
    ctx = fake_context(3, seed=1, work_dir=tmp_path)
    trained = ResidualSacMethod(cfg).train(ctx)
    assert trained.extra["gradient_steps"] > 0
    nominal = ResidualSacMethod(tiny_config(gate="none")).train(fake_context(1, seed=1))

    def setpoints(policy, seed):
        env = FakeInsertionEnv(ctx.max_episode_steps)
        evaluate(env, policy, [seed])
        return np.array(env.actions)
    free = len(RESIDUAL_AXES[axes])     # the residual may move u[:free] (both axes are prefixes)
    moved = False
    for seed in ctx.curve_seeds:
        got, nom = setpoints(trained.policy, seed), setpoints(nominal.policy, seed)
        assert got.shape == nom.shape
        assert np.array_equal(got[:, free:3], nom[:, free:3])
        np.testing.assert_allclose(got[:, 3:], nom[:, 3:], rtol=0, atol=1e-12)
        moved |= bool(np.any(got[:, :free] != nom[:, :free]))
    assert moved, "the residual must have moved the set-point somewhere for the test to mean much"
    policy, _ = load_policy(tmp_path, ctx.demos, ctx.max_episode_steps)
    assert [o.to_record() for o in evaluate(ctx.make_env(), policy, ctx.curve_seeds)] == \
        final_eval(trained, ctx)
    with pytest.raises(ValueError, match="residual_axes must be one of pose, position, lateral"):
        tiny_config(residual_axes="xyz")


@pytest.mark.parametrize("n_step, learning_starts, held_back", [(2, 0, 1), (3, 1, 2)])
def test_updates_wait_for_stored_transitions_with_n_step_returns(n_step, learning_starts,
                                                                 held_back):
    """With n-step returns the buffer trails an episode's decisions by n − 1 until it ends, so
    the first update waits for ``learning_starts`` *stored* transitions (counting decisions, it
    sampled an empty buffer and failed), and never samples an empty one. Always on, one update
    per decision: in the first episode n = 3 waiting for one transition skips two decisions,
    n = 2 waiting for none skips the one whose transition is held back."""
    ctx = fake_context(2, seed=0, curve_every=2)
    r = ResidualSacMethod(tiny_config(gate="always", n_step=n_step, batch_size=4,
                                      learning_starts=learning_starts)).train(ctx)
    assert r.extra["decisions"] > 2 * n_step
    assert r.extra["gradient_steps"] == r.extra["decisions"] - held_back
