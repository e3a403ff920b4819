"""Residual SAC: stable-baselines3's SAC learning the residual of the ProMP (the train loop).

The methods ``residual-always``, ``residual-distance-gate`` and ``residual-variance-gate`` are this
class with a different gate. The SAC update is SB3's (``SAC.train``); this module only drives it:

Training loop (one place, ``ResidualSacMethod._train_episode``)
---------------------------------------------------------------
Per training episode (reset seeds ``ctx.train_seeds``), per gated decision of the semi-MDP
``ResidualEnv`` (``resbench.baselines.residual.semi_mdp``):

1. action ``u``: a sample of SAC's stochastic tanh-Gaussian actor, which starts as an almost
   zero residual with small noise (``init_mean_scale``, ``init_log_std``: the method starts as
   the ProMP, Silver et al. 2018); with ``random_warmup``, instead uniform in [-1, 1]^dim
   (dim = the number of ``residual_axes``, 3 by default) from a seeded generator while the
   buffer holds fewer than ``learning_starts`` transitions (SB3's warm-up);
2. ``ResidualEnv.step(u)`` → the k ≥ 1 base rewards up to the next decision;
3. the transition ``(s, u, Σ_{i<k} γⁱ rᵢ, s', done, γᵏ)`` goes into ``SmdpReplayBuffer``, whose
   per-transition discount γᵏ SB3's ``SAC.train`` uses in its target
   ``y = r + (1 − done) γᵏ (min_j Q̄_j(s', a') − α log π(a'|s'))`` (SMDP Q-learning; k = 1 for
   every decision of the ``always`` and ``variance`` gates);
4. once the buffer holds ``learning_starts`` transitions (and at least one), every
   ``train_freq`` decisions:
   ``SAC.train(gradient_steps, batch_size)`` (incremental updates; update-to-data ratio
   ``gradient_steps / train_freq``); for the first ``actor_burn_in`` stored transitions of it
   only the critics learn (critic burn-in, Silver et al. 2018; 0 by default).

The episode's end (phase 1, the task's last step, where success is judged) is treated as a true
terminal (``done = 1``, no bootstrap): the phase is part of the observation, so the finite horizon
is a property of the state, not a time limit cutting an infinite task.

At the protocol's curve budgets (``ctx.curve_budgets``: 0, K, 2K, ... training episodes) the
test policy (``SacConfig.test_policy``: by default seeded draws of the tanh-Gaussian actor, the
policy SAC optimises; or its squashed mean) is evaluated on the protocol's curve subset
(``ctx.curve_point``); after the last training episode ``train`` returns that policy and
the runner scores it on the whole held-out evaluation set (``resbench.protocol``). The test
policy's weights (``SacConfig.test_actor``) are by default a tracked copy, the moving average
of the actor's weights over its gradient steps (``ema``), or the actor's own (``last``), or the
actor at the end of the best window of training episodes (``best-window``; chosen from training
episodes only); ``ActorSelection`` (``resbench.baselines.sac.actors``) tracks all three in every
run. Training resets use the protocol's training stream (``ctx.train_seeds``), disjoint from it.

Determinism
-----------
SB3 is seeded with ``seed=ctx.seed`` (it seeds ``random``, numpy's and torch's global generators
— SB3 samples replay batches with ``np.random`` and actions with torch's global generator, so
they cannot be passed as arguments here); torch runs single-threaded on the CPU. Same seed, same
machine → the same record up to wall times (``wall_time_s`` and ``extra.time_split_s``, where
the run's time went: env, gradient steps, actor, curve evaluations). With ``ctx.work_dir`` set,
each curve point and the end of training write a checkpoint that ``train`` resumes from,
bit-identically, and the saved policy (``resbench.baselines.sac.checkpoint``).
"""

from __future__ import annotations

import time
from contextlib import nullcontext
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from stable_baselines3 import SAC

from resbench.baselines.base import Method, Policy, RunContext, Trained
from resbench.baselines.priors.nominal import fit_promp
from resbench.baselines.residual.gates import make_gate
from resbench.baselines.residual.promp_composition import ResidualComposer
from resbench.baselines.residual.semi_mdp import ResidualEnv
from resbench.baselines.sac.actors import ActorSelection, make_test_policy
from resbench.baselines.sac.algorithm import actor_held, build_model
from resbench.baselines.sac.buffers import SmdpReplayBuffer, n_step_transitions
from resbench.baselines.sac.checkpoint import (
    CHECKPOINT_JSON, POLICY_CLASS, load_checkpoint, save_checkpoint, save_policy)
from resbench.baselines.sac.config import SacConfig, embed_action


@dataclass
class TrainCounters:
    """What a training run has done so far (saved in its checkpoints, ``vars`` as JSON)."""

    episodes: int = 0
    """Training episodes done."""
    decisions: int = 0
    """Gated decisions taken."""
    stored: int = 0
    """Transitions added to the buffer: the decisions, less (with ``n_step`` > 1) the last
    n − 1 of the running episode, which are held back until n have built up or it ends."""
    base_steps: int = 0
    """Base env steps of training episodes."""
    no_decision_episodes: int = 0
    """Training episodes without any gated step."""
    updates: int = 0
    """Gradient steps done."""
    successes: int = 0
    """Training episodes that ended in success (exploration diagnostic)."""
    sim_s: float = 0.0
    """Wall time in the env during training (resets and steps: physics + 1 kHz controller +
    task code), s."""
    gradient_s: float = 0.0
    """Wall time in ``SAC.train`` (gradient steps), s."""
    act_s: float = 0.0
    """Wall time choosing actions (actor forward), s."""
    eval_s: float = 0.0
    """Wall time of the curve points' evaluations, s."""


@dataclass
class _Run:
    """The moving parts of one training run, shared by the steps of ``train``."""

    model: SAC
    explore: np.random.Generator
    """The warm-up's generator (``SacConfig.random_warmup``)."""
    selection: ActorSelection
    work_dir: Path | None
    counters: TrainCounters
    curve: list[dict]


class ResidualSacMethod(Method):
    """Residual SAC over the ProMP with a gate (module docstring)."""

    config_class = SacConfig
    policy_class = POLICY_CLASS

    def fingerprint_episodes(self, max_episode_steps: int) -> int:
        """The episodes that fill the warm-up and the actor's burn-in, and two more of updates
        (at most one transition per policy step: an episode stores no more than its length)."""
        c = self.config
        return -(-(c.learning_starts + c.actor_burn_in) // max_episode_steps) + 2

    def train(self, ctx: RunContext) -> Trained:
        c = self.config
        torch.set_num_threads(1)
        promp = fit_promp(ctx, c.demos, c.promp)
        T = ctx.max_episode_steps
        gate = make_gate(c.gate, promp, T, radius=c.gate_radius, eps=c.gate_eps)
        model = build_model(c, ctx.seed)
        explore = np.random.default_rng(np.random.SeedSequence([ctx.seed, 2]))
        run = _Run(model, explore, ActorSelection(model, c.ema_tau, c.select_window),
                   Path(ctx.work_dir) if ctx.work_dir is not None else None,
                   TrainCounters(), [])
        resumed_from = self._resume(run, ctx)
        policy = make_test_policy(model, ResidualComposer(promp, gate, c.scale, T,
                                                          c.last_action_feature, c.increment),
                                  c.test_policy, ctx.seed, run.selection.actor(c.test_actor),
                                  axes=c.axes)
        env = ctx.make_env()
        try:
            renv = ResidualEnv(env, promp, gate, c.scale, T, reset_seeds=ctx.train_seeds,
                               last_action_feature=c.last_action_feature,
                               increment=c.increment)
            renv.seeds_used = run.counters.episodes
            self._train_episodes(run, ctx, env, renv, policy)
        finally:
            env.close()
        return Trained(policy=policy, curve=run.curve, extra=self._extra(run, resumed_from),
                       checkpoint=run.work_dir)

    # -- the steps of ``train`` ----------------------------------------------------------------
    def _resume(self, run: _Run, ctx: RunContext) -> int | None:
        """Continue from the checkpoint in ``run.work_dir``, if there is one: the training
        episode it was written after (None: a fresh run)."""
        if run.work_dir is None or not (run.work_dir / CHECKPOINT_JSON).exists():
            return None
        counters, run.curve = load_checkpoint(run.work_dir, self, ctx, run.model, run.explore,
                                              run.selection)
        run.counters = TrainCounters(**counters)
        if run.counters.episodes > ctx.train_episodes:
            raise ValueError(f"the checkpoint in {run.work_dir} has {run.counters.episodes} "
                             f"training episodes, more than the {ctx.train_episodes} asked "
                             f"for; use a fresh work_dir")
        return run.counters.episodes

    def _checkpoint(self, run: _Run, ctx: RunContext) -> None:
        """The checkpoint and the saved policy, with a ``work_dir``."""
        if run.work_dir is not None:
            save_checkpoint(run.work_dir, self, ctx, run.model, run.explore, run.counters,
                            run.curve, run.selection)
            save_policy(run.work_dir, self, ctx, run.model, run.selection)

    def _train_episodes(self, run: _Run, ctx: RunContext, env, renv: ResidualEnv,
                        policy: Policy) -> None:
        """Training episodes up to the budget, a curve point (and a checkpoint) at each curve
        budget, and a checkpoint at the end."""
        counters, curve = run.counters, run.curve
        budgets = set(ctx.curve_budgets)
        while True:
            done_points = {p["train_episodes"] for p in curve}
            if counters.episodes in budgets and counters.episodes not in done_points:
                t0 = time.perf_counter()
                curve.append(ctx.curve_point(env, policy, counters.episodes,
                                             decisions=counters.decisions))
                counters.eval_s += time.perf_counter() - t0
                self._checkpoint(run, ctx)
            if counters.episodes >= ctx.train_episodes:
                break
            self._train_episode(run.model, renv, run.explore, counters, run.selection)
            last = f", last curve point {curve[-1]['success_rate']:.0%}" if curve else ""
            ctx.progress(counters.episodes, ctx.train_episodes,
                         f"decisions {counters.decisions}{last}")
        self._checkpoint(run, ctx)

    def _extra(self, run: _Run, resumed_from: int | None) -> dict:
        """The record's ``extra``: what the run did and where its time went."""
        counters, selection = run.counters, run.selection
        return {
            "decisions": counters.decisions,
            "base_steps": counters.base_steps,
            "gated_fraction": counters.decisions / max(counters.base_steps, 1),
            "no_decision_episodes": counters.no_decision_episodes,
            "gradient_steps": counters.updates,
            "train_successes": counters.successes,
            "test_actor": {"name": self.config.test_actor, "best_window_rate": selection.best_rate,
                           "best_window_episode": selection.best_episode},
            "resumed_from_episode": resumed_from,
            # Where the time went (s; the run's, summed over resumes): env (physics, the 1 kHz
            # controller, task code), gradient steps, actor forward passes, curve evaluations.
            "time_split_s": {"sim": counters.sim_s, "gradient": counters.gradient_s,
                             "act": counters.act_s, "eval": counters.eval_s},
        }

    # -- one training episode --------------------------------------------------------------------
    def _train_episode(self, model: SAC, renv: ResidualEnv, explore: np.random.Generator,
                       counters: TrainCounters, selection: ActorSelection | None = None) -> None:
        """One training episode of the semi-MDP (steps 1–4 of the module docstring)."""
        c = self.config
        buffer: SmdpReplayBuffer = model.replay_buffer
        steps_before = renv.base_steps
        clock = time.perf_counter
        t0 = clock()
        obs, info = renv.reset()
        counters.sim_s += clock() - t0
        pending: list = []          # decisions not yet stored (n_step > 1), this episode only
        if info["decision"]:
            done = False
            while not done:
                # 1. the action, 2. the decision's step
                t0 = clock()
                if c.random_warmup and counters.stored < c.learning_starts:
                    u = explore.uniform(-1.0, 1.0, len(c.axes)).astype(np.float32)
                else:
                    u = model.policy.predict(obs, deterministic=False)[0]
                t1 = clock()
                next_obs, _, terminated, truncated, info = renv.step(embed_action(u, c.axes))
                counters.act_s += t1 - t0
                counters.sim_s += clock() - t1
                done = terminated or truncated
                # 3. the transition(s)
                k = info["n_steps"]
                reward = sum(c.gamma ** i * r for i, r in enumerate(info["rewards"]))
                pending.append((obs, u, reward, c.gamma ** k))
                self._store(buffer, pending, next_obs, done, counters)
                counters.decisions += 1
                model.num_timesteps += 1
                # 4. the update
                self._update(model, counters, selection)
                obs = next_obs
        else:
            counters.no_decision_episodes += 1
        success = bool(info["base"]["success"])
        counters.successes += int(success)
        counters.base_steps += renv.base_steps - steps_before
        counters.episodes += 1
        if selection is not None:
            selection.after_episode(success, counters.episodes)

    def _store(self, buffer: SmdpReplayBuffer, pending: list, next_obs: np.ndarray, done: bool,
               counters: TrainCounters) -> None:
        """Step 3: the transitions that ``pending`` has ready go into the buffer."""
        for tr in n_step_transitions(pending, next_obs, done, self.config.n_step):
            buffer.add(tr[0][None], tr[3][None], tr[1][None], np.array([tr[2]]),
                       np.array([tr[4]]), [{"discount": tr[5]}])
            counters.stored += 1

    def _update(self, model: SAC, counters: TrainCounters,
                selection: ActorSelection | None) -> None:
        """Step 4: SB3's update, once the buffer holds ``learning_starts`` transitions, every
        ``train_freq`` decisions (with the actor held during the critic burn-in)."""
        c = self.config
        if counters.stored >= max(c.learning_starts, 1) and \
                counters.decisions % c.train_freq == 0:
            t0 = time.perf_counter()
            burn_in = counters.stored < c.learning_starts + c.actor_burn_in
            with actor_held(model) if burn_in else nullcontext():
                model.train(gradient_steps=c.gradient_steps, batch_size=c.batch_size)
            if selection is not None:
                selection.after_update(c.gradient_steps)
            counters.gradient_s += time.perf_counter() - t0
            counters.updates += c.gradient_steps
