"""The semi-MDP the ProMP's residual sees: ``ResidualEnv``, one step per gated decision.

Steps with β = 0 are not residual decisions: the residual's action is multiplied by zero, so it
has no effect on the environment and the actor/critic would receive no gradient signal about it
(Q(s, a) cannot depend on an action that was never applied). Storing such steps would fill the
replay buffer with transitions whose action is noise, diluting the batches with samples that
teach nothing. ``ResidualEnv`` therefore exposes only the gated steps: ``step(u)`` applies the
residual at the current gated step, then advances the base env with the nominal action through
every following β = 0 step, summing their rewards, and returns the observation at the next gated
step (or the episode's end). A transition thus goes from one decision to the next and covers
``k = info["n_steps"] ≥ 1`` base steps (options / SMDP Q-learning, Sutton, Precup & Singh 1999):
its Bellman target is ``Σ_{i<k} γⁱ r_{t+i} + γᵏ V(s')``; ``info["rewards"]`` holds the k base
rewards so a learner can discount them (``resbench.baselines.sac`` does). The nominal steps before
the first decision of an episode belong to no decision; their return is reported in the reset
info. An episode with no gated step at all is run to its end by ``reset`` (nominally), which
returns ``info["decision"] = False`` together with the episode's outcome; the learner gets no
transition from it and must not call ``step``.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from resbench.baselines.priors.promp import ProMP
from resbench.baselines.residual.gates import Gate
from resbench.baselines.residual.promp_composition import ResidualComposer, ResidualScale


class ResidualEnv(gym.Wrapper):
    """The residual's semi-MDP over a base env: one step per gated decision (module docstring).

    Args:
        env: base env with the object-centric layout ``obs = [p(3), q(4), v(3), ω(3), phase]``,
            pose set-point actions (7,) and ``truncated`` at the episode's last step.
        promp: the task's ProMP (conditioned on each episode's start by the wrapper).
        gate: β(t), e.g. from ``make_gate``.
        scale: residual bounds.
        n_steps: policy steps per episode (``RunContext.max_episode_steps``).
        reset_seeds: optional sequence of seeds; ``reset()`` without a seed uses the next one
            (the training stream), so a learner's episodes are reproducible.

    Observation: (33,) features; action: (6,) in [-1, 1]. ``step`` returns the summed reward of
    the k ≥ 1 base steps it covers; ``info`` adds ``n_steps`` (k), ``rewards`` (the k rewards),
    ``episode_step`` (base step of the next decision), ``episode_return`` (base return so far)
    and the base env's last info under ``base``. ``reset`` info adds ``decision`` (False: no
    gated step in this episode, which is already over), ``pre_decision_return``,
    ``pre_decision_steps`` and, when the episode is over, ``episode_return`` and ``base``.
    """

    def __init__(self, env: gym.Env, promp: ProMP, gate: Gate, scale: ResidualScale,
                 n_steps: int, reset_seeds: list[int] | None = None,
                 last_action_feature: bool = True, increment: float | None = None):
        super().__init__(env)
        self.composer = ResidualComposer(promp, gate, scale, n_steps, last_action_feature,
                                         increment)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (self.composer.feature_dim,),
                                                np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (6,), np.float32)
        self._seeds = list(reset_seeds) if reset_seeds is not None else None
        self._next_seed = 0
        self._obs: np.ndarray | None = None
        self._step = 0
        self._done = True
        self._return = 0.0
        self.gated_steps = 0
        """Base steps taken with β = 1 (= decisions) since construction."""
        self.base_steps = 0
        """Base steps taken since construction."""

    # -- internals ------------------------------------------------------------------------------
    def _base_step(self, action: np.ndarray):
        obs, r, terminated, truncated, info = self.env.step(action)
        self._obs, self._step = obs, self._step + 1
        self._return += float(r)
        self.base_steps += 1
        return float(r), bool(terminated), bool(truncated), info

    def _advance_nominal(self) -> tuple[list[float], bool, bool, dict | None]:
        """Nominal steps until the next gated step or the episode's end."""
        rewards, terminated, truncated, info = [], False, False, None
        while self._step < self.composer.n_steps and \
                self.composer.beta(self._obs, self._step) == 0:
            r, terminated, truncated, info = self._base_step(
                self.composer.action(self._step, 0, None))
            rewards.append(r)
            if terminated or truncated:
                break
        if self._step >= self.composer.n_steps:
            truncated = True
        return rewards, terminated, truncated, info

    # -- gymnasium API --------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        if seed is None and self._seeds is not None:
            if self._next_seed >= len(self._seeds):
                raise RuntimeError(f"ResidualEnv: all {len(self._seeds)} reset seeds are used; "
                                   "pass more reset_seeds or an explicit seed")
            seed = self._seeds[self._next_seed]
            self._next_seed += 1
        obs, info = self.env.reset(seed=seed, options=options)
        self._obs, self._step, self._return = obs, 0, 0.0
        self.composer.begin(obs)
        rewards, terminated, truncated, last = self._advance_nominal()
        self._done = terminated or truncated
        info = dict(info, decision=not self._done, pre_decision_return=float(sum(rewards)),
                    pre_decision_steps=len(rewards), seed=seed)
        if self._done:
            info.update(episode_return=self._return, base=last)
        return self.composer.features(self._obs, min(self._step, self.composer.n_steps - 1)), info

    def step(self, action):
        if self._done:
            raise RuntimeError("ResidualEnv.step called on a finished episode (or one without "
                               "any gated step: check reset's info['decision']); call reset()")
        a = self.composer.action(self._step, 1, np.asarray(action, dtype=float))
        r, terminated, truncated, info = self._base_step(a)
        self.gated_steps += 1
        rewards = [r]
        if not (terminated or truncated):
            more, terminated, truncated, last = self._advance_nominal()
            rewards += more
            info = last if last is not None else info
        if self._step >= self.composer.n_steps:
            truncated = True
        self._done = terminated or truncated
        out = {"n_steps": len(rewards), "rewards": rewards, "episode_step": self._step,
               "episode_return": self._return, "base": info}
        feats = self.composer.features(self._obs, min(self._step, self.composer.n_steps - 1))
        return feats, float(sum(rewards)), terminated, truncated, out

    @property
    def episode_step(self) -> int:
        """Base step of the current decision."""
        return self._step

    @property
    def seeds_used(self) -> int:
        """How many of ``reset_seeds`` have been consumed."""
        return self._next_seed

    @seeds_used.setter
    def seeds_used(self, n: int) -> None:
        self._next_seed = int(n)
