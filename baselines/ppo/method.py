"""Residual PPO on a BC prior: a = π_IL(s) + c ⊙ tanh(u),  u ~ π_θ(·|s) Gaussian, PPO (rsl-rl-lib).

Methods ``residual-ppo``, ``uncertainty-loss-ppo`` (λ > 0) and ``uncertainty-reward-ppo`` (α > 0)
are this class with different ``uncertainty_loss_coef`` / ``uncertainty_reward_coef``.

Composition (``residual.bc_composition.ResidualVecEnv``, per step, per env)
-------------------------------------------------------------------------
- π_IL: the frozen BC prior (``resbench.baselines.priors``), trained first exactly as the ``bc``
  method trains it with the same cell seed (``prior``: a ``BcMethodConfig``; its files go to
  ``work_dir/prior``);
- u ∈ R^A: rsl_rl's Gaussian actor (``MLPModel`` + ``GaussianDistribution``) sample; PPO's
  ratio and entropy are those of u;
- the residual a_res = c ⊙ tanh(u) is bounded by the per-component scale c (``residual_scale``,
  in the action's units); the actor's last layer is scaled by ``init_mean_scale`` and its
  bias zeroed, so the initial residual mean is ≈ 0 and the method starts as the prior (Silver
  et al., "Residual Policy Learning", 2018);
- the env executes a = clip(π_IL(s) + a_res, low, high) (the action space's finite bounds);
- reward r + α σ(s) ‖a_res‖ (``resbench.baselines.residual.uncertainty``; α = 0 except
  for ``uncertainty-reward-ppo``); σ(s) is also put in the observations (group ``"sigma"``, not an
  input of the networks) so the PPO update of ``uncertainty-loss-ppo`` reads it from storage.

``resbench.baselines.ppo.algorithm.UncertaintyLossPPO`` subclasses rsl_rl's ``PPO`` at its
documented seam, ``update``: the same feed-forward update plus −λ E_b[σ(s_b) ‖c ⊙ tanh(μ_θ(s_b))‖];
with λ = 0 it equals ``PPO.update`` bit for bit (tested, so the test fails if upstream's update
moves). The envs: ``resbench.baselines.envs.rsl_vec_env.TaskVecEnv`` (in-process or worker
processes).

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

Resume: with a ``work_dir`` the run saves its state every ``RESUME_EVERY`` iterations and, run
again, continues from it bit for bit (``resbench.baselines.ppo.checkpoint``).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from rsl_rl.runners import OnPolicyRunner

from resbench.baselines.base import Method, RunContext, Trained, curve_point, evaluate_batched
from resbench.baselines.envs.batch import EnvBatch, WorkerPool
from resbench.baselines.envs.rsl_vec_env import TaskVecEnv
from resbench.baselines.ppo.checkpoint import (
    POLICY_CLASS, RESUME_DIR, RESUME_JSON, load_resume, save_policy, save_resume)
from resbench.baselines.ppo.config import ResidualPpoConfig
from resbench.baselines.ppo.runner import make_runner
from resbench.baselines.priors.bc_checkpoint import load_bc
from resbench.baselines.priors.bc_method import BcMethod
from resbench.baselines.priors.bc_policy import BcPolicy
from resbench.baselines.residual.bc_composition import (
    ResidualPolicy, ResidualVecEnv, action_bounds)
from resbench.baselines.residual.uncertainty import DemoUncertainty
from resbench.baselines.torch_state import state_digest
from resbench.core.config import to_dict
from resbench.tasks.demos.dataset import load_dataset

_RNG_TAG = 4
"""Second word of the SeedSequence that seeds torch for rsl_rl (``SeedSequence([seed, 4])``)."""
RESUME_EVERY = 20
"""Iterations between two resume states (20 × 16 envs × 32 steps ≈ 10k env steps)."""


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


@dataclass
class _Plan:
    """The run's schedule (module docstring, "Budget, schedule and score")."""

    T: int
    """Policy steps per episode."""
    n_env: int
    """Envs stepped together."""
    per_iter: int
    """Env steps per PPO iteration."""
    budget: int
    """The cell's budget in env steps."""
    n_iter: int
    """PPO iterations of the run."""
    curve_at: dict[int, list[int]]
    """Iteration → the curve budgets scored after it."""
    ckpt_at: list[int]
    """Iterations of the scored checkpoints."""

    @classmethod
    def of(cls, ctx: RunContext, c: ResidualPpoConfig) -> "_Plan":
        T, n_env = ctx.max_episode_steps, c.num_envs
        per_iter = n_env * c.num_steps_per_env
        budget = ctx.train_episodes * T
        n_iter = budget // per_iter
        if n_iter < 1:
            raise ValueError(f"a budget of {budget} env steps ({ctx.train_episodes} episodes × "
                             f"{T}) is less than one PPO iteration ({n_env} envs × "
                             f"{c.num_steps_per_env} steps = {per_iter}); raise the budget or "
                             f"lower workers / envs_per_worker / num_steps_per_env")
        curve_at: dict[int, list[int]] = {}
        for b in _schedule(list(ctx.curve_budgets), c.max_curve_points):
            curve_at.setdefault(min(b * T // per_iter, n_iter), []).append(b)
        ckpt_at = checkpoint_iterations(budget, c.checkpoint_interval_steps, c.score_checkpoints,
                                        per_iter, n_iter)
        return cls(T, n_env, per_iter, budget, n_iter, curve_at, ckpt_at)


@dataclass
class _Loop:
    """What the training loop has gathered so far (a resume state saves and restores it)."""

    curve: list[dict] = field(default_factory=list)
    checkpoints: list[dict] = field(default_factory=list)
    evals: dict[int, dict] = field(default_factory=dict)
    """Iteration → its policy's evaluation on the curve subset (each evaluated once)."""
    train_eps: list[dict] = field(default_factory=list)
    """The training episodes ended, with their iteration."""
    t_update: float = 0.0
    t_eval: float = 0.0

    def to_json(self, iteration: int) -> dict:
        """The loop's state before iteration ``iteration``'s update (``save_resume``)."""
        return {"iteration": iteration, "curve": self.curve, "checkpoints": self.checkpoints,
                "evals": {str(k): v for k, v in self.evals.items()},
                "train_episodes": self.train_eps, "learn_time_s": self.t_update,
                "eval_time_s": self.t_eval}

    @classmethod
    def from_json(cls, loop: dict) -> "_Loop":
        return cls(curve=loop["curve"], checkpoints=loop["checkpoints"],
                   evals={int(k): v for k, v in loop["evals"].items()},
                   train_eps=loop["train_episodes"], t_update=loop["learn_time_s"],
                   t_eval=loop["eval_time_s"])


@dataclass
class _Run:
    """The built parts of one training run, shared by the steps of ``train``."""

    ctx: RunContext
    work: Path
    prior: BcPolicy
    scale: np.ndarray
    runner: OnPolicyRunner
    inner: TaskVecEnv
    venv: ResidualVecEnv
    policy: ResidualPolicy
    eval_envs: EnvBatch | WorkerPool
    """The curve and checkpoint evaluations' envs."""
    identity: dict
    """What a resume state must belong to."""
    resume_dir: Path | None


class ResidualPpoMethod(Method):
    """Residual PPO over a BC prior (module docstring)."""

    config_class = ResidualPpoConfig
    policy_class = POLICY_CLASS

    def fingerprint_episodes(self, max_episode_steps: int) -> int:
        """The episodes of two PPO iterations (``num_envs × num_steps_per_env`` env steps each):
        two updates, the second from a rollout of the first's policy."""
        c = self.config
        return -(-2 * c.num_envs * c.num_steps_per_env // max_episode_steps)

    def train(self, ctx: RunContext) -> Trained:
        c = self.config
        torch.set_num_threads(1)
        t_start = time.perf_counter()
        work = Path(ctx.work_dir) if ctx.work_dir is not None else \
            Path(tempfile.mkdtemp(prefix="resbench-ppo-"))
        # 1. the prior and its data's σ(s)
        prior_out, prior, sigma = self._prior(ctx, work)
        # 2. envs, runner, schedule
        plan = _Plan.of(ctx, c)
        seeds = list(ctx.train_seeds)
        low, high, scale = self._action_layout(ctx)
        identity = {"config": to_dict(c), "seed": ctx.seed, "iterations": plan.n_iter,
                    "steps_per_iteration": plan.per_iter, "max_episode_steps": plan.T,
                    "curve_budgets": list(ctx.curve_budgets)}
        resume_dir = Path(ctx.work_dir) / RESUME_DIR if ctx.work_dir is not None else None
        # curve and checkpoint evaluations: one env per training worker, in processes of their
        # own (idle while training steps), so both cores evaluate too
        eval_envs = WorkerPool(ctx.make_env, [1] * c.workers, wrist_of=None) if c.workers \
            else EnvBatch(ctx.make_env, 1, wrist_of=None)
        inner = None
        try:
            inner = TaskVecEnv(ctx.make_env, plan.n_env,
                               lambda i, k: seeds[(k * plan.n_env + i) % len(seeds)],
                               workers=c.workers, max_episode_length=plan.T,
                               end_lost=c.end_lost_episodes)
            venv = ResidualVecEnv(inner, prior.act, scale, sigma, low, high,
                                  c.uncertainty_reward_coef, c.bootstrap_time_outs,
                                  c.success_bonus)
            seed = int(np.random.SeedSequence([ctx.seed, _RNG_TAG]).generate_state(1)[0])
            runner = make_runner(venv, c, seed)
            pairing = self._pairing(prior, runner, seeds)
            policy = ResidualPolicy(prior, runner.alg.get_policy(), scale, low, high)
            run = _Run(ctx, work, prior, scale, runner, inner, venv, policy, eval_envs,
                       identity, resume_dir)
            # 3. training, from a resume state if there is one
            loop, resumed_from = self._resume(run)
            self._iterate(run, plan, loop, resumed_from)
            save_policy(work, self, ctx, prior, runner, policy.scale)
        finally:
            eval_envs.close()
            if inner is not None:
                inner.close()
        wall = time.perf_counter() - t_start
        extra = self._extra(run, plan, loop, wall, sigma, prior_out, resumed_from)
        extra["pairing"] = pairing
        return Trained(policy=policy, curve=loop.curve, extra=extra, checkpoint=work,
                       eval_workers=c.workers)

    # -- the steps of ``train`` ----------------------------------------------------------------
    def _prior(self, ctx: RunContext, work: Path) -> tuple[Trained, BcPolicy, DemoUncertainty]:
        """The ``bc`` method's training of the prior (files in ``work/prior``), the prior, and
        σ(s) over the wrist positions of the episodes it was fitted to."""
        prior_out = BcMethod(self.config.prior).train(
            dataclasses.replace(ctx, work_dir=work / "prior"))
        prior = load_bc(work / "prior")
        ds = load_dataset(prior_out.dataset)
        held_out = set(prior_out.extra["val_episode_ids"] or [])
        fit_ids = [i for i in prior_out.extra["episode_ids"] if i not in held_out]
        return prior_out, prior, DemoUncertainty.from_dataset(ds, fit_ids)

    @staticmethod
    def _pairing(prior: BcPolicy, runner: OnPolicyRunner, train_seeds: list[int]) -> dict:
        """What the arms of one seed must share for a paired comparison (``extra.pairing``):
        digests of the prior's weights, of the residual's initial actor and critic (before any
        update or resume) and of the training envs' reset seeds, in the order drawn."""
        return {"prior": state_digest(prior.state_dict()),
                "residual_init": state_digest(runner.alg.actor.state_dict()),
                "critic_init": state_digest(runner.alg.critic.state_dict()),
                "train_resets": hashlib.sha256(json.dumps([int(s) for s in train_seeds])
                                                .encode()).hexdigest()[:16]}

    def _action_layout(self, ctx: RunContext
                       ) -> tuple[np.ndarray | None, np.ndarray | None, np.ndarray]:
        """The action space's finite bounds and the residual scale c, from a probe env."""
        probe = ctx.make_env()
        try:
            low, high = action_bounds(probe.action_space)
            scale = self.config.scale_vector(int(np.prod(probe.action_space.shape)))
        finally:
            probe.close()
        return low, high, scale

    def _resume(self, run: _Run) -> tuple[_Loop, int | None]:
        """The loop's state, restored with the runner and the envs from the resume state if
        there is one, and the iteration it was saved before (None: a fresh run)."""
        if run.resume_dir is None or not (run.resume_dir / RESUME_JSON).exists():
            return _Loop(), None
        saved = load_resume(run.resume_dir, run.identity, run.runner, run.inner, run.venv)
        return _Loop.from_json(saved), saved["iteration"]

    def _iterate(self, run: _Run, plan: _Plan, loop: _Loop, resumed_from: int | None) -> None:
        """The PPO iterations up to ``plan.n_iter``: before each update, the curve points and
        checkpoints due and (every ``RESUME_EVERY``) a resume state; after the last, the last
        ones due."""
        for it in range(resumed_from or 0, plan.n_iter + 1):
            self._set_gain(run, plan, it)
            if it != resumed_from:          # a resumed iteration's are in its state
                self._score(run, plan, loop, it)
            if it == plan.n_iter:
                break
            if run.resume_dir is not None and it > 0 and it % RESUME_EVERY == 0 \
                    and it != resumed_from:
                save_resume(run.resume_dir, run.identity, run.runner, run.inner, run.venv,
                            loop.to_json(it))
            self._learn(run, plan, loop, it)

    def _set_gain(self, run: _Run, plan: _Plan, it: int) -> None:
        """The residual scale of iteration ``it`` (``residual_warmup_steps``' ramp; c itself
        when it is off) in the training envs and in the policy that is evaluated and saved."""
        gain = self.config.residual_gain(it, plan.per_iter)
        scale = (gain * run.scale).astype(np.float32) if gain != 1.0 else run.scale
        run.venv.scale = scale
        run.policy.scale = scale

    def _evaluate(self, run: _Run, loop: _Loop, it: int) -> dict:
        """Iteration ``it``'s policy on the curve subset (evaluated once, then remembered)."""
        if it not in loop.evals:
            t0 = time.perf_counter()
            outs = evaluate_batched(run.eval_envs, run.policy, run.ctx.curve_seeds)
            loop.t_eval += time.perf_counter() - t0
            loop.evals[it] = {"successes": [o.success for o in outs],
                              "mean_return": float(np.mean([o.ret for o in outs]))}
        return loop.evals[it]

    def _score(self, run: _Run, plan: _Plan, loop: _Loop, it: int) -> None:
        """The curve points and the scored checkpoint (saved) due at iteration ``it``."""
        for b in plan.curve_at.get(it, []):
            e = self._evaluate(run, loop, it)
            loop.curve.append(curve_point(b, e["successes"], mean_return=e["mean_return"],
                                          env_steps=it * plan.per_iter))
        if it in plan.ckpt_at:
            e = self._evaluate(run, loop, it)
            path = save_policy(run.work / "checkpoints" / f"iter_{it}", self, run.ctx,
                               run.prior, run.runner, run.policy.scale)
            loop.checkpoints.append({"iteration": it, "env_steps": it * plan.per_iter,
                                     "success_rate": float(np.mean(e["successes"])),
                                     "mean_return": e["mean_return"], "path": str(path)})

    def _learn(self, run: _Run, plan: _Plan, loop: _Loop, it: int) -> None:
        """One PPO iteration (rollout and update), its time outside the envs counted."""
        sim0 = run.inner.sim_time_s
        t0 = time.perf_counter()
        run.runner.learn(1)
        loop.t_update += (time.perf_counter() - t0) - (run.inner.sim_time_s - sim0)
        loop.train_eps.extend({**e, "iteration": it} for e in run.inner.pop_completed())
        recent = [e["success"] for e in loop.train_eps[-64:]]
        run.ctx.progress(it + 1, plan.n_iter, f"env steps {(it + 1) * plan.per_iter}, train "
                         f"success {np.mean(recent or [0]):.0%}")

    def _extra(self, run: _Run, plan: _Plan, loop: _Loop, wall: float, sigma: DemoUncertainty,
               prior_out: Trained, resumed_from: int | None) -> dict:
        """The record's ``extra`` (module docstring)."""
        c, inner, runner, venv, train_eps = self.config, run.inner, run.runner, run.venv, \
            loop.train_eps
        steps = plan.n_iter * plan.per_iter
        return {
            "score_last_checkpoints": float(np.mean([k["success_rate"]
                                                     for k in loop.checkpoints])),
            "checkpoints": loop.checkpoints, "env_steps": steps, "env_step_budget": plan.budget,
            "iterations": plan.n_iter, "steps_per_iteration": plan.per_iter,
            "num_envs": plan.n_env, "workers": c.workers,
            "train_episodes_completed": len(train_eps),
            "train_success_rate": float(np.mean([e["success"] for e in train_eps]))
            if train_eps else None,
            "train_curve": train_curve(train_eps, plan.n_iter, plan.per_iter),
            "sim_time_s": inner.sim_time_s, "learn_time_s": loop.t_update,
            "eval_time_s": loop.t_eval, "wall_time_s": wall,
            "env_steps_per_s": steps / max(inner.sim_time_s + loop.t_update, 1e-9),
            "final_learning_rate": runner.alg.learning_rate,
            "final_action_std": runner.alg.get_policy().distribution.std_param.detach()
            .mean().item(),
            "uncertainty_bonus_sum": venv.bonus_sum, "action_clip": venv.clip_counts,
            "sigma_points": sigma.n_points, "prior": prior_out.extra,
            "resumed_from_iteration": resumed_from,
        }
