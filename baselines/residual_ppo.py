"""Residual PPO on a BC prior: a = π_IL(s) + c ⊙ tanh(u),  u ~ π_θ(·|s) Gaussian, PPO (rsl-rl-lib).

Methods ``residual-ppo``, ``uncertainty-loss-ppo`` (λ > 0) and ``uncertainty-reward-ppo`` (α > 0)
are this class with different ``uncertainty_loss_coef`` / ``uncertainty_reward_coef``.

Composition (``resbench.baselines.bc_residual.ResidualVecEnv``, per step, per env)
-------------------------------------------------------------------------------------
- π_IL: the frozen BC prior (``resbench.baselines.bc``), trained first exactly as the ``bc``
  method trains it with the same cell seed (``prior``: a ``BcMethodConfig``; its files go to
  ``work_dir/prior``);
- u ∈ R^A: rsl_rl's Gaussian actor (``MLPModel`` + ``GaussianDistribution``) sample; PPO's
  ratio and entropy are those of u;
- the residual a_res = c ⊙ tanh(u) is bounded by the per-component scale c (``residual_scale``,
  in the action's units); the actor's last layer is scaled by ``init_mean_scale`` and its
  bias zeroed, so the initial residual mean is ≈ 0 and the method starts as the prior (Silver
  et al., "Residual Policy Learning", 2018);
- the env executes a = clip(π_IL(s) + a_res, low, high) (the action space's finite bounds);
- reward r + α σ(s) ‖a_res‖ (``resbench.baselines.uncertainty``; α = 0 except for
  ``uncertainty-reward-ppo``); σ(s) is also put in the observations (group ``"sigma"``, not an
  input of the networks) so the PPO update of ``uncertainty-loss-ppo`` reads it from storage.

``resbench.baselines.uncertainty_ppo.UncertaintyLossPPO`` subclasses rsl_rl's ``PPO`` at its
documented seam, ``update``: the same feed-forward update plus −λ E_b[σ(s_b) ‖c ⊙ tanh(μ_θ(s_b))‖];
with λ = 0 it equals ``PPO.update`` bit for bit (tested, so the test fails if upstream's update
moves). The envs: ``resbench.baselines.vec_env.TaskVecEnv`` (in-process or worker processes).

Budget, schedule and score
--------------------------
The cell's budget is **env steps = train_episodes × max_episode_steps** (e.g. trigger-lever:
60-step episodes, so ``--train-episodes 3334`` ≈ 200k steps). A PPO iteration collects
``num_steps_per_env`` steps from each of ``num_envs = workers × envs_per_worker`` envs; the run
does ⌊budget / steps per iteration⌋ iterations (never more than the budget; a budget below one
iteration is an error). Training resets take the protocol's training seeds: env i's k-th
episode uses ``ctx.train_seeds[(k·num_envs + i) mod len]`` (they are reused only in the last,
unfinished episodes, or if episodes fail early).

Curve: at up to ``max_curve_points`` of the protocol's curve budgets b (evenly spaced, the
first included), the deterministic policy (u = μ_θ(s)) of the last iteration with ≤ b·T env
steps is evaluated on the protocol's curve subset; points carry ``env_steps``.

Score: checkpoints at the env-step targets budget − k · ``checkpoint_interval_steps``,
k = 0 .. ``score_checkpoints`` − 1 (each the last iteration not past it; the final policy is
k = 0), are each evaluated on the protocol's curve subset and saved to
``work_dir/checkpoints/iter_<j>/``; ``Trained.extra["score_last_checkpoints"]`` is their mean
success rate — the study's score. The runner still scores the final policy on the whole
evaluation set (the record's ``success_rate``); a study that wants each checkpoint on the whole
set runs ``benchmark eval --policy`` on the saved directories. (Targets that fall in the same
iteration count once, so a budget under 2 intervals averages fewer checkpoints.)

``Trained.extra`` also holds ``train_curve`` (the training episodes' success rate and return
in tenths of the run) and the cost split: ``sim_time_s`` (batched env steps and resets:
physics, task code, pipes), ``learn_time_s`` (the rest of ``OnPolicyRunner.learn``: policy
inference during the rollout, prior and σ(s), PPO's update), ``eval_time_s`` (curve and
checkpoint evaluations), ``env_steps_per_s`` (env steps / (sim + learn)), and the run's
``env_steps``, ``iterations``, ``train_success_rate`` and the prior's ``bc`` extra (``prior``).

Evaluation runs on both cores: the curve and checkpoint evaluations over ``workers`` env
processes of their own, one env each (``resbench.baselines.base.evaluate_batched``; they wait
while training steps), and the runner's final score likewise (``Trained.eval_workers``). The
policy is stateless, so the outcomes are those of one env evaluating the seeds in turn.

Randomness: the prior as the ``bc`` method (``SeedSequence([seed, 3])``); rsl_rl draws its
initial weights, action noise and minibatch permutations from torch's global generator (no
argument for it), seeded with ``SeedSequence([seed, 4])``. One torch thread.

Resume: with a ``work_dir``, every ``RESUME_EVERY`` iterations (before that iteration's update)
the run writes ``work_dir/resume/ppo_state-<hash>.safetensors`` (actor, critic, Adam moments,
torch's generator; a new file each time, the previous one deleted after) and then
``ppo_state.json`` (iteration, learning rate, curve, checkpoints and evaluations so far,
timers, the identity it belongs to, the tensor file's name and SHA-256, and the vector env's
state: per env its episode counter, the current episode's seed, return and actions). The JSON
is written last and atomically, so a run killed while saving keeps the previous state whole;
nothing is pickled. ``train`` finding one of the same
identity retrains the prior (deterministic), restores everything and replays each env's
in-flight episode from its seed with its actions (the envs are deterministic given both), so
the continuation is the uninterrupted run, bit for bit (tested); the record says
``resumed_from_iteration``.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import io
import json
import math
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Literal

import numpy as np
import torch
from rsl_rl.env import VecEnv
from rsl_rl.models import MLPModel
from rsl_rl.runners import OnPolicyRunner
from safetensors.torch import load as load_tensors
from safetensors.torch import save as save_tensors
from tensordict import TensorDict

from resbench.baselines.base import (Method, RunContext, Trained, check_episode_steps, curve_point,
                                     evaluate_batched)
from resbench.baselines.bc import BcPolicy, load_bc, save_bc
from resbench.baselines.bc_method import DART_PRIOR, BcMethod, BcMethodConfig
from resbench.baselines.bc_residual import ResidualPolicy, ResidualVecEnv, action_bounds
from resbench.baselines.uncertainty import DemoUncertainty
from resbench.baselines.torch_state import optimizer_from, optimizer_to, read_state, write_state
from resbench.baselines.uncertainty_ppo import UncertaintyLossPPO
from resbench.baselines.vec_env import EnvBatch, TaskVecEnv, WorkerPool
from resbench.core.atomic import atomic_write
from resbench.core.config import apply_overrides, to_dict
from resbench.tasks.demos.dataset import load_dataset

__all__ = ["ResidualPolicy", "ResidualPpoConfig", "ResidualPpoMethod", "ResidualVecEnv",
           "UncertaintyLossPPO", "load_policy", "make_runner", "save_policy", "train_cfg"]

POLICY_CLASS = "residual-ppo"
POLICY_TENSORS = "policy.safetensors"
POLICY_JSON = "policy.json"
_RNG_TAG = 4
RESUME_DIR, RESUME_TENSORS, RESUME_JSON = "resume", "ppo_state.safetensors", "ppo_state.json"
RESUME_EVERY = 20
"""Iterations between two resume states (20 × 16 envs × 32 steps ≈ 10k env steps)."""
_RESUME_FORMAT = 1


@dataclass(frozen=True)
class ResidualPpoConfig:
    """Configuration of residual PPO (the three ``*-ppo`` methods). Unknown keys are an error."""

    prior: BcMethodConfig = field(
        default_factory=lambda: BcMethodConfig(**DART_PRIOR))
    """The BC prior: teacher data, subset and fit, as the ``bc`` method's config; by default
    the ``bc-dart`` prior (``DART_PRIOR``: a prior trained on noise-free demonstrations
    succeeded on 0 % of trigger-lever's held-out episodes, the DART prior on 46 %)."""
    residual_scale: tuple[float, ...] = (0.02, 0.02, 0.02, 0.1, 0.1, 0.1, 0.15)
    """c: the largest residual per action component, action units (a_res = c ⊙ tanh(u)). The
    values are for the first components; the last value also covers every further one. The
    default is the hand tasks' layout: wrist x, y, z 2 cm, roll, pitch, yaw 0.1 rad, finger
    joints 0.15 rad."""
    init_mean_scale: float = 0.01
    """Factor on the actor's last-layer weights (bias zeroed): initial residual mean ≈ 0."""
    init_std: float = 0.1
    """Initial std of u (before the tanh): exploration ≈ ±0.1 c at u = 0 (2 mm on the wrist).
    The hand tasks' priors tolerate little noise: on trigger-lever (SAPIEN, seed 0, 30k steps,
    bc-dart prior at 46 %) std 0.5 made every training episode fail and PPO unlearnt the prior
    (curve 60 % → 0 %, held-out 0 %); std 0.1 kept it (held-out 48 %)."""
    uncertainty_loss_coef: float = 0.0
    """λ ≥ 0 of −λ E[σ(s) ‖c ⊙ tanh(μ_θ(s))‖] in the PPO loss (``uncertainty-loss-ppo``)."""
    uncertainty_reward_coef: float = 0.0
    """α ≥ 0 of the reward term α σ(s) ‖a_res‖ (``uncertainty-reward-ppo``)."""
    workers: int = 2
    """Worker processes simulating the envs (0: all in the training process)."""
    envs_per_worker: int = 8
    """Envs per worker process (with ``workers = 0``: envs in the training process)."""
    num_steps_per_env: int = 32
    """Steps per env per PPO iteration (rollout length)."""
    num_learning_epochs: int = 5
    """PPO epochs over each rollout."""
    num_mini_batches: int = 4
    """Minibatches per epoch."""
    learning_rate: float = 1e-3
    """Adam step size (initial value: the adaptive schedule adjusts it to ``desired_kl``)."""
    desired_kl: float = 0.01
    """Target KL of rsl_rl's adaptive learning-rate schedule."""
    critic_learning_rate: float = 0.0
    """The critic's own fixed Adam step size; 0 (the default): rsl_rl's one step size for
    actor and critic. With the small exploration std the hand priors need, KL(old ‖ new)
    exceeds 2 × ``desired_kl`` even at the schedule's floor of 1e-5 (write-on-paper and
    trigger-lever, SAPIEN: 0.02–0.07 per minibatch at 1e-5), so the shared step size sits at
    1e-5 from the first update on, for the critic too."""
    clipped_value_loss: bool = True
    """rsl_rl's clipped value loss (the value may move ±``clip_param`` per update where that
    helps the loss; in return units)."""
    clip_param: float = 0.2
    """PPO ratio clip ε."""
    gamma: float = 0.99
    """Discount per policy step."""
    lam: float = 0.95
    """GAE λ."""
    entropy_coef: float = 0.0
    """Entropy bonus coefficient."""
    value_loss_coef: float = 1.0
    """Value loss coefficient."""
    max_grad_norm: float = 1.0
    """Gradient norm clip of actor and critic."""
    hidden_dims: tuple[int, ...] = (256, 256, 128)
    """Hidden layers of the actor and of the critic (rsl_rl ``MLPModel``s)."""
    activation: Literal["elu", "relu", "tanh"] = "elu"
    """Hidden-layer nonlinearity."""
    obs_normalization: bool = True
    """Empirical observation normalization in actor and critic (rsl_rl's)."""
    bootstrap_time_outs: bool = False
    """Bootstrap at the episode's time limit (rsl_rl's ``time_outs``). Off: the suite's tasks
    observe their phase t / T, so the horizon is part of the state and its end a true terminal
    (as in residual SAC)."""
    end_lost_episodes: bool = True
    """End a training episode at the step where the task reports that it can no longer
    succeed (``info["success_possible"]`` False: a per-step tracking bound of its success
    condition broke), as a true terminal (no bootstrap): the early termination of
    motion-tracking RL (DeepMimic, Peng et al. 2018; ManipTrans). The hand tasks' dense
    rewards keep paying past a broken bound, so without it PPO raised the return and not the
    success (study 6's first runs: curve returns 80 → 91–96 and 51 → 65–74, success flat or
    falling). Chosen on seeds 100–102 (not the study's), write-on-paper SAPIEN, 50k steps:
    training success 31.6 → 40.7 % and 22.9 → 33.3 % where the prior succeeds at times,
    5.1 → 4.5 % from seed 102's nearly useless prior (results/README.md). Tasks without
    ``success_possible`` are unaffected; evaluation always runs whole episodes."""
    success_bonus: float = 0.0
    """Reward added at the step that ends a successful training episode (the task's
    ``info["success"]``), in the task reward's units; 0: the task's reward alone. 50 (about
    half an episode's return) on top of ``end_lost_episodes`` lowered the training success on
    seeds 100 and 101 (40.7 → 30.4 %, 33.3 → 30.0 %), so it is off."""
    max_curve_points: int = 20
    """At most this many curve points below the budget (module docstring)."""
    score_checkpoints: int = 3
    """Checkpoints averaged in ``score_last_checkpoints``."""
    checkpoint_interval_steps: int = 20_000
    """Env steps between those checkpoints."""

    def __post_init__(self) -> None:
        if not self.residual_scale or any(not (math.isfinite(s) and s > 0)
                                          for s in self.residual_scale):
            raise ValueError(f"residual_scale must list positive numbers, got "
                             f"{self.residual_scale!r}")
        if not (isinstance(self.critic_learning_rate, (int, float))
                and math.isfinite(self.critic_learning_rate) and self.critic_learning_rate >= 0):
            raise ValueError(f"critic_learning_rate must be > 0, or 0 for the actor's step "
                             f"size, got {self.critic_learning_rate!r}")
        for name in ("init_std", "learning_rate", "clip_param", "desired_kl", "max_grad_norm"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)!r}")
        for name in ("init_mean_scale", "uncertainty_loss_coef", "uncertainty_reward_coef",
                     "success_bonus", "entropy_coef", "value_loss_coef"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)!r}")
        for name in ("envs_per_worker", "num_steps_per_env", "num_learning_epochs",
                     "num_mini_batches", "max_curve_points", "score_checkpoints",
                     "checkpoint_interval_steps"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"{name} must be an integer >= 1, got {v!r}")
        if isinstance(self.workers, bool) or not isinstance(self.workers, int) \
                or self.workers < 0:
            raise ValueError(f"workers must be an integer >= 0, got {self.workers!r}")
        if not (0 <= self.gamma <= 1 and 0 <= self.lam <= 1):
            raise ValueError(f"gamma and lam must be in [0, 1], got {self.gamma}, {self.lam}")
        if not self.hidden_dims or any(h < 1 for h in self.hidden_dims):
            raise ValueError(f"hidden_dims must be positive, got {self.hidden_dims!r}")

    @property
    def num_envs(self) -> int:
        return max(self.workers, 1) * self.envs_per_worker

    def scale_vector(self, act_dim: int) -> np.ndarray:
        """c (act_dim,): ``residual_scale`` with its last value repeated."""
        s = list(self.residual_scale)[:act_dim]
        return np.asarray(s + [s[-1]] * (act_dim - len(s)), dtype=np.float32)


# ----------------------------------------------------------------------------- runner
def _actor_cfg(c: ResidualPpoConfig) -> dict:
    return {"class_name": "rsl_rl.models:MLPModel", "hidden_dims": list(c.hidden_dims),
            "activation": c.activation, "obs_normalization": c.obs_normalization,
            "distribution_cfg": {"class_name": "rsl_rl.modules.distribution:GaussianDistribution",
                                 "init_std": c.init_std, "std_type": "scalar"}}


def train_cfg(c: ResidualPpoConfig, act_dim: int) -> dict:
    """The ``OnPolicyRunner`` train config of ``c`` (rsl-rl-lib 5.5.1 layout)."""
    algorithm = {"class_name": "rsl_rl.algorithms:PPO", "num_learning_epochs":
                 c.num_learning_epochs, "num_mini_batches": c.num_mini_batches,
                 "clip_param": c.clip_param, "gamma": c.gamma, "lam": c.lam,
                 "value_loss_coef": c.value_loss_coef, "entropy_coef": c.entropy_coef,
                 "learning_rate": c.learning_rate, "max_grad_norm": c.max_grad_norm,
                 "schedule": "adaptive", "desired_kl": c.desired_kl,
                 "use_clipped_value_loss": c.clipped_value_loss}
    if c.uncertainty_loss_coef > 0 or c.critic_learning_rate > 0:
        algorithm.update({"class_name": "resbench.baselines.uncertainty_ppo:UncertaintyLossPPO",
                          "uncertainty_coef": c.uncertainty_loss_coef,
                          "residual_scale": c.scale_vector(act_dim).tolist(),
                          "critic_learning_rate": c.critic_learning_rate or None})
    critic = {k: v for k, v in _actor_cfg(c).items() if k != "distribution_cfg"}
    return {"num_steps_per_env": c.num_steps_per_env, "save_interval": 10 ** 9,
            "obs_groups": {"actor": ["policy"], "critic": ["policy"]},
            "actor": _actor_cfg(c), "critic": critic, "algorithm": algorithm,
            "check_for_nan": True}


def make_runner(venv: VecEnv, c: ResidualPpoConfig, seed: int) -> OnPolicyRunner:
    """An ``OnPolicyRunner`` (no logging) on ``venv``, torch seeded with ``seed``, its actor's
    last layer scaled by ``init_mean_scale`` (bias 0)."""
    torch.manual_seed(seed)
    with contextlib.redirect_stdout(io.StringIO()):        # it prints the models
        runner = OnPolicyRunner(venv, train_cfg(c, venv.num_actions), log_dir=None, device="cpu")
    last = runner.alg.actor.mlp[-1]
    with torch.no_grad():
        last.weight.mul_(c.init_mean_scale)
        last.bias.zero_()
    return runner


def train_curve(episodes: list[dict], n_iter: int, per_iter: int, parts: int = 10) -> list[dict]:
    """The training episodes (stochastic policy) in ``parts`` equal spans of the run's
    iterations: per span its last env step, episodes ended, their success rate and mean return
    (``None`` where none ended) — whether the learner improves, on every training episode
    rather than the few curve episodes."""
    out = []
    for k in range(parts):
        lo, hi = n_iter * k // parts, n_iter * (k + 1) // parts
        span = [e for e in episodes if lo <= e.get("iteration", -1) < hi]
        out.append({"env_steps": hi * per_iter, "episodes": len(span),
                    "success_rate": float(np.mean([e["success"] for e in span]))
                    if span else None,
                    "mean_return": float(np.mean([e["return"] for e in span]))
                    if span else None})
    return out


def checkpoint_iterations(budget: int, interval: int, count: int, per_iter: int,
                          n_iter: int) -> list[int]:
    """The iterations of the scored checkpoints: for the env-step targets budget − k · interval,
    k = 0 .. count − 1, the last iteration not past each (the final iteration ``n_iter`` for k =
    0). Targets before the run's start are left out, and targets in the same iteration count
    once, so a budget under ``count − 1`` intervals scores fewer checkpoints, never the untrained
    policy in place of a missing one."""
    targets = (budget - k * interval for k in range(count))
    return sorted({t // per_iter for t in targets if t >= 0} | {n_iter})[-count:]


def _schedule(budgets: list[int], max_points: int) -> list[int]:
    """At most ``max_points`` of ``budgets``, evenly spaced, the first included."""
    if len(budgets) <= max_points:
        return list(budgets)
    idx = np.unique(np.round(np.linspace(0, len(budgets) - 1, max_points)).astype(int))
    return [budgets[i] for i in idx]


class ResidualPpoMethod(Method):
    """Residual PPO over a BC prior (module docstring)."""

    config_class = ResidualPpoConfig
    policy_class = POLICY_CLASS

    def train(self, ctx: RunContext) -> Trained:
        c = self.config
        torch.set_num_threads(1)
        t_start = time.perf_counter()
        work = Path(ctx.work_dir) if ctx.work_dir is not None else \
            Path(tempfile.mkdtemp(prefix="resbench-ppo-"))
        # 1. the prior and its data's σ(s)
        prior_out = BcMethod(c.prior).train(dataclasses.replace(ctx, work_dir=work / "prior"))
        prior = load_bc(work / "prior")
        ds = load_dataset(prior_out.dataset)
        held_out = set(prior_out.extra["val_episode_ids"] or [])
        fit_ids = [i for i in prior_out.extra["episode_ids"] if i not in held_out]
        sigma = DemoUncertainty.from_dataset(ds, fit_ids)
        # 2. envs, runner, schedule
        T, n_env = ctx.max_episode_steps, c.num_envs
        per_iter = n_env * c.num_steps_per_env
        budget = ctx.train_episodes * T
        n_iter = budget // per_iter
        if n_iter < 1:
            raise ValueError(f"a budget of {budget} env steps ({ctx.train_episodes} episodes × "
                             f"{T}) is less than one PPO iteration ({n_env} envs × "
                             f"{c.num_steps_per_env} steps = {per_iter}); raise the budget or "
                             f"lower workers / envs_per_worker / num_steps_per_env")
        seeds = list(ctx.train_seeds)
        probe = ctx.make_env()
        try:
            low, high = action_bounds(probe.action_space)
            scale = c.scale_vector(int(np.prod(probe.action_space.shape)))
        finally:
            probe.close()
        curve_at: dict[int, list[int]] = {}
        for b in _schedule(list(ctx.curve_budgets), c.max_curve_points):
            curve_at.setdefault(min(b * T // per_iter, n_iter), []).append(b)
        ckpt_at = checkpoint_iterations(budget, c.checkpoint_interval_steps, c.score_checkpoints,
                                        per_iter, n_iter)
        curve, checkpoints, evals = [], [], {}
        train_eps: list[dict] = []
        t_update = t_eval = 0.0
        identity = {"config": to_dict(c), "seed": ctx.seed, "iterations": n_iter,
                    "steps_per_iteration": per_iter, "max_episode_steps": T,
                    "curve_budgets": list(ctx.curve_budgets)}
        resume_dir = Path(ctx.work_dir) / RESUME_DIR if ctx.work_dir is not None else None
        resumed_from = None
        # curve and checkpoint evaluations: one env per training worker, in processes of their
        # own (idle while training steps), so both cores evaluate too
        eval_envs = WorkerPool(ctx.make_env, [1] * c.workers, wrist_of=None) if c.workers \
            else EnvBatch(ctx.make_env, 1, wrist_of=None)
        inner = None
        try:
            inner = TaskVecEnv(ctx.make_env, n_env,
                               lambda i, k: seeds[(k * n_env + i) % len(seeds)],
                               workers=c.workers, max_episode_length=T,
                               end_lost=c.end_lost_episodes)
            venv = ResidualVecEnv(inner, prior.act, scale, sigma, low, high,
                                  c.uncertainty_reward_coef, c.bootstrap_time_outs,
                                  c.success_bonus)
            seed = int(np.random.SeedSequence([ctx.seed, _RNG_TAG]).generate_state(1)[0])
            runner = make_runner(venv, c, seed)
            policy = ResidualPolicy(prior, runner.alg.get_policy(), scale, low, high)

            def evaluate_now(it: int) -> dict:
                nonlocal t_eval
                if it not in evals:
                    t0 = time.perf_counter()
                    outs = evaluate_batched(eval_envs, policy, ctx.curve_seeds)
                    t_eval += time.perf_counter() - t0
                    evals[it] = {"successes": [o.success for o in outs],
                                 "mean_return": float(np.mean([o.ret for o in outs]))}
                return evals[it]

            if resume_dir is not None and (resume_dir / RESUME_JSON).exists():
                loop = load_resume(resume_dir, identity, runner, inner, venv)
                resumed_from = loop["iteration"]
                curve, checkpoints, train_eps = loop["curve"], loop["checkpoints"], \
                    loop["train_episodes"]
                evals = {int(k): v for k, v in loop["evals"].items()}
                t_update, t_eval = loop["learn_time_s"], loop["eval_time_s"]
            for it in range(resumed_from or 0, n_iter + 1):
                if it != resumed_from:          # a resumed iteration's are in its state
                    for b in curve_at.get(it, []):
                        e = evaluate_now(it)
                        curve.append(curve_point(b, e["successes"],
                                                 mean_return=e["mean_return"],
                                                 env_steps=it * per_iter))
                    if it in ckpt_at:
                        e = evaluate_now(it)
                        path = save_policy(work / "checkpoints" / f"iter_{it}", self, ctx,
                                           prior, runner, scale)
                        checkpoints.append({"iteration": it, "env_steps": it * per_iter,
                                            "success_rate": float(np.mean(e["successes"])),
                                            "mean_return": e["mean_return"],
                                            "path": str(path)})
                if it == n_iter:
                    break
                if resume_dir is not None and it > 0 and it % RESUME_EVERY == 0 \
                        and it != resumed_from:
                    save_resume(resume_dir, identity, runner, inner, venv, {
                        "iteration": it, "curve": curve, "checkpoints": checkpoints,
                        "evals": {str(k): v for k, v in evals.items()},
                        "train_episodes": train_eps, "learn_time_s": t_update,
                        "eval_time_s": t_eval})
                sim0 = inner.sim_time_s
                t0 = time.perf_counter()
                runner.learn(1)
                t_update += (time.perf_counter() - t0) - (inner.sim_time_s - sim0)
                train_eps.extend({**e, "iteration": it} for e in inner.pop_completed())
                ctx.progress(it + 1, n_iter, f"env steps {(it + 1) * per_iter}, train success "
                             f"{np.mean([e['success'] for e in train_eps[-64:]] or [0]):.0%}")
            save_policy(work, self, ctx, prior, runner, scale)
        finally:
            eval_envs.close()
            if inner is not None:
                inner.close()
        wall = time.perf_counter() - t_start
        steps = n_iter * per_iter
        extra = {
            "score_last_checkpoints": float(np.mean([k["success_rate"] for k in checkpoints])),
            "checkpoints": checkpoints, "env_steps": steps, "env_step_budget": budget,
            "iterations": n_iter, "steps_per_iteration": per_iter, "num_envs": n_env,
            "workers": c.workers, "train_episodes_completed": len(train_eps),
            "train_success_rate": float(np.mean([e["success"] for e in train_eps]))
            if train_eps else None,
            "train_curve": train_curve(train_eps, n_iter, per_iter),
            "sim_time_s": inner.sim_time_s, "learn_time_s": t_update, "eval_time_s": t_eval,
            "wall_time_s": wall, "env_steps_per_s": steps / max(inner.sim_time_s + t_update,
                                                                1e-9),
            "final_learning_rate": runner.alg.learning_rate,
            "final_action_std": runner.alg.get_policy().distribution.std_param.detach()
            .mean().item(),
            "uncertainty_bonus_sum": venv.bonus_sum, "action_clip": venv.clip_counts,
            "sigma_points": sigma.n_points, "prior": prior_out.extra,
            "resumed_from_iteration": resumed_from,
        }
        return Trained(policy=policy, curve=curve, extra=extra, checkpoint=work,
                       eval_workers=c.workers)


# ----------------------------------------------------------------------------- resume
def save_resume(directory: Path, identity: dict, runner: OnPolicyRunner, inner: TaskVecEnv,
                venv: ResidualVecEnv, loop: dict) -> None:
    """The run's state before iteration ``loop["iteration"]``'s update (module docstring):
    the tensors, then the JSON that commits them."""
    directory.mkdir(parents=True, exist_ok=True)
    alg = runner.alg
    tensors = {f"actor.{k}": v.detach().clone().contiguous()
               for k, v in alg.actor.state_dict().items()}
    tensors.update({f"critic.{k}": v.detach().clone().contiguous()
                    for k, v in alg.critic.state_dict().items()})
    tensors["rng.torch"] = torch.get_rng_state().clone()
    optim = optimizer_to("optim", alg.optimizer, tensors)
    # a new tensor file named by its hash, then the JSON that commits it (kill-safe)
    write_state(directory, RESUME_TENSORS.removesuffix(".safetensors"), tensors,
                {"format": _RESUME_FORMAT, "identity": identity, "loop": loop,
                 "learning_rate": alg.learning_rate, "optimizer": optim,
                 "env": inner.state(), "bonus_sum": venv.bonus_sum,
                 "clip_counts": venv.clip_counts}, RESUME_JSON)


def load_resume(directory: Path, identity: dict, runner: OnPolicyRunner, inner: TaskVecEnv,
                venv: ResidualVecEnv) -> dict:
    """Restore ``runner``, torch's generator and the envs from ``directory`` in place; return
    the loop's state. ``ValueError`` for another run's state or a damaged file."""
    meta = json.loads((directory / RESUME_JSON).read_text())
    if meta.get("format") != _RESUME_FORMAT:
        raise ValueError(f"{directory / RESUME_JSON}: resume format {meta.get('format')!r}, "
                         f"expected {_RESUME_FORMAT}; delete {directory} to restart the run")
    if meta["identity"] != json.loads(json.dumps(identity)):
        raise ValueError(f"the resume state in {directory} belongs to another configuration, "
                         f"seed or budget; delete it (or use another work_dir) to start afresh")
    tensors = read_state(directory, meta, RESUME_JSON, f"delete {directory} to restart the run")
    alg = runner.alg
    for name, model in (("actor", alg.actor), ("critic", alg.critic)):
        model.load_state_dict({k[len(name) + 1:]: v for k, v in tensors.items()
                               if k.startswith(f"{name}.")}, strict=True)
    alg.optimizer.load_state_dict(optimizer_from(meta["optimizer"], tensors))
    alg.learning_rate = meta["learning_rate"]
    inner.restore(meta["env"])
    venv.bonus_sum = meta["bonus_sum"]
    venv.clip_counts = meta.get("clip_counts")      # None: saved before the counts existed
    venv.resync()
    torch.set_rng_state(tensors["rng.torch"])
    return meta["loop"]


# ----------------------------------------------------------------------------- save / load
def save_policy(directory: Path, method: ResidualPpoMethod, ctx: RunContext, prior: BcPolicy,
                runner: OnPolicyRunner, scale: np.ndarray) -> Path:
    """``directory/prior/`` (``save_bc``), ``policy.safetensors`` (the actor's state: weights,
    std, normalizer) and then ``policy.json`` (class, config, dims, scale, seed, episode length,
    SHA-256 of the tensors), atomically, the JSON last."""
    directory = Path(directory)
    save_bc(directory / "prior", prior, epoch=method.config.prior.bc.epochs)
    actor = runner.alg.get_policy()
    blob = save_tensors({k: v.detach().clone().contiguous() for k, v in
                         actor.state_dict().items()})
    with atomic_write(directory / POLICY_TENSORS, "wb") as f:
        f.write(blob)
    meta = {"format": 1, "policy_class": POLICY_CLASS, "config": to_dict(method.config),
            "obs_dim": actor.obs_dim, "act_dim": int(len(scale)),
            "residual_scale": [float(s) for s in scale], "seed": ctx.seed,
            "max_episode_steps": ctx.max_episode_steps, "files": [POLICY_TENSORS, "prior/"],
            "tensors_sha256": hashlib.sha256(blob).hexdigest()}
    with atomic_write(directory / POLICY_JSON) as f:
        json.dump(meta, f, indent=1, sort_keys=True)
    return directory


def load_policy(work_dir: Path, demos: Callable[[int, int], np.ndarray] | None,
                max_episode_steps: int, action_low: np.ndarray | None = None,
                action_high: np.ndarray | None = None
                ) -> tuple[Callable[[np.ndarray, int], np.ndarray], dict]:
    """The deterministic residual-PPO policy saved in ``work_dir`` and its identity
    (``POLICY_LOADERS["residual-ppo"]``). Reads only ``policy.json``, ``policy.safetensors``
    and ``prior/`` (``load_bc``); ``demos`` is not used. The residual is clipped to the prior's
    action bounds (the env's, saved with the prior) unless ``action_low/high`` are given.
    ``ValueError`` for missing or damaged files or another episode length."""
    work_dir = Path(work_dir)
    try:
        meta = json.loads((work_dir / POLICY_JSON).read_text())
        blob = (work_dir / POLICY_TENSORS).read_bytes()
    except (OSError, json.JSONDecodeError) as e:
        raise ValueError(f"{work_dir} holds no readable residual-PPO policy ({e})") from None
    if not isinstance(meta, dict) or meta.get("policy_class") != POLICY_CLASS:
        raise ValueError(f"{work_dir / POLICY_JSON}: not a {POLICY_CLASS} policy")
    if hashlib.sha256(blob).hexdigest() != meta.get("tensors_sha256"):
        raise ValueError(f"{work_dir / POLICY_TENSORS} does not match {POLICY_JSON}")
    check_episode_steps(meta, max_episode_steps, work_dir)
    cfg = apply_overrides(ResidualPpoConfig(), meta["config"], f"{work_dir / POLICY_JSON}")
    prior = load_bc(work_dir / "prior")
    obs = TensorDict({"policy": torch.zeros(1, meta["obs_dim"])}, batch_size=[1])
    cls_cfg = {k: v for k, v in _actor_cfg(cfg).items() if k != "class_name"}
    actor = MLPModel(obs, {"actor": ["policy"]}, "actor", meta["act_dim"], **cls_cfg)
    try:
        actor.load_state_dict(load_tensors(blob), strict=True)
    except Exception as e:  # safetensors / load_state_dict errors
        raise ValueError(f"{work_dir / POLICY_TENSORS}: does not fit the actor ({e})") from None
    low = action_low if action_low is not None else _finite(prior.action_low)
    high = action_high if action_high is not None else _finite(prior.action_high)
    scale = np.asarray(meta["residual_scale"], dtype=np.float32)
    return ResidualPolicy(prior, actor.eval(), scale, low, high), {
        "class": POLICY_CLASS, "seed": meta["seed"], "config": meta["config"]}


def _finite(t: torch.Tensor) -> np.ndarray | None:
    v = t.numpy()
    return v if np.isfinite(v).any() else None
