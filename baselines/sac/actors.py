"""What residual SAC evaluates: the candidate test actors (``SacConfig.test_actor``) tracked
during training, and the test policy (``SacConfig.test_policy``) built from one of them."""

from __future__ import annotations

import copy
from collections import deque
from typing import Callable

import numpy as np
import torch
from stable_baselines3 import SAC

from resbench.baselines.residual.promp_composition import ResidualComposer, residual_policy
from resbench.baselines.sac.config import TEST_ACTORS, embed_action


class ActorSelection:
    """The candidate test actors of ``SacConfig.test_actor``, tracked in every run: the weight
    average (``ema``) and the best training window's actor (``best-window``). Copies of the
    actor that training never reads, so a run's training is the same whichever is tested."""

    def __init__(self, model: SAC, tau: float, window: int):
        self.model, self.tau, self.window = model, tau, window
        self.ema, self.best = frozen_copy(model.actor), frozen_copy(model.actor)
        self.recent: deque[int] = deque(maxlen=window)
        """Success (0/1) of the last ``window`` training episodes."""
        self.best_rate = -1.0
        """Success rate of the best window so far (−1: no whole window yet)."""
        self.best_episode = 0
        """Training episodes done when ``best`` was copied (0: the initial actor)."""

    def actor(self, name: str):
        """The actor module of the test actor ``name`` (``TEST_ACTORS``)."""
        actors = dict(zip(TEST_ACTORS, (self.model.actor, self.ema, self.best)))
        return actors[name]

    def after_update(self, steps: int) -> None:
        """``steps`` gradient steps were taken: θ̄ ← θ̄ + τ' (θ − θ̄), τ' = 1 − (1 − τ)^steps."""
        t = 1.0 - (1.0 - self.tau) ** steps
        with torch.no_grad():
            for avg, p in zip(self.ema.parameters(), self.model.actor.parameters()):
                avg.lerp_(p, t)

    def after_episode(self, success: bool, episodes: int) -> None:
        """Training episode number ``episodes`` (counted from 1) ended with ``success``."""
        self.recent.append(int(bool(success)))
        if len(self.recent) == self.window:
            rate = sum(self.recent) / self.window
            if rate >= self.best_rate:
                self.best.load_state_dict(self.model.actor.state_dict())
                self.best_rate, self.best_episode = rate, episodes

    def state(self, tensors: dict[str, torch.Tensor]) -> dict:
        """Put the copies' weights into ``tensors``; return the rest as JSON."""
        for name, module in (("ema", self.ema), ("best", self.best)):
            for k, v in module.state_dict().items():
                tensors[f"select.{name}.{k}"] = v.detach().clone().contiguous()
        return {"recent": list(self.recent), "best_rate": self.best_rate,
                "best_episode": self.best_episode}

    def restore(self, meta: dict, tensors: dict[str, torch.Tensor]) -> None:
        """Back to what ``state`` saved (``meta`` its JSON, ``tensors`` the weights)."""
        for name, module in (("ema", self.ema), ("best", self.best)):
            prefix = f"select.{name}."
            module.load_state_dict({k[len(prefix):]: v for k, v in tensors.items()
                                    if k.startswith(prefix)})
        if "successes" in meta:     # checkpoints before ``recent``: every episode's outcome
            meta = dict(meta, recent=meta["successes"][-self.window:])
        self.recent = deque((int(x) for x in meta["recent"]), maxlen=self.window)
        self.best_rate, self.best_episode = float(meta["best_rate"]), int(meta["best_episode"])


def frozen_copy(actor):
    """An independent copy of SB3's actor (weights only: no optimizer, no gradients)."""
    optimizer = getattr(actor, "optimizer", None)
    actor.optimizer = None
    try:
        twin = copy.deepcopy(actor)
    finally:
        actor.optimizer = optimizer
    twin.requires_grad_(False)
    twin.set_training_mode(False)
    return twin


def deterministic_actor(model: SAC, weights=None) -> Callable[[np.ndarray], np.ndarray]:
    """The squashed mean action ``u = tanh(μ(features))`` of the model's actor, or of
    ``weights`` (another actor module of the same shape): SB3's ``predict`` of that actor (an
    SB3 ``Actor`` is a ``BasePolicy`` that squashes its output)."""
    net = model.actor if weights is None else weights

    def actor(features: np.ndarray) -> np.ndarray:
        return net.predict(features, deterministic=True)[0]
    return actor


def sampled_actor(model: SAC, seed: int, weights=None):
    """``(actor, reseed)``: ``actor(features)`` draws ``u = tanh(μ + σ ε)``, ε ~ N(0, I), from the
    actor's Gaussian (SB3's ``get_action_dist_params``: the same μ and clamped log σ it samples
    in training; of ``weights`` if given, another actor module); ``reseed(obs)`` restarts ε's
    generator from ``seed`` and ``obs``."""
    net = model.actor if weights is None else weights
    rng = np.random.default_rng(0)

    def reseed(obs: np.ndarray) -> None:
        nonlocal rng
        bits = np.frombuffer(np.ascontiguousarray(obs, dtype=np.float64).tobytes(), np.uint32)
        rng = np.random.default_rng([int(seed) & 0xFFFFFFFF, *bits.tolist()])

    def actor(features: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            mean, log_std, _ = net.get_action_dist_params(
                torch.as_tensor(np.asarray(features, dtype=np.float32)[None]))
        mu, sigma = mean.numpy()[0].astype(float), np.exp(log_std.numpy()[0].astype(float))
        return np.tanh(mu + sigma * rng.standard_normal(mu.shape)).astype(np.float32)
    return actor, reseed


def make_test_policy(model: SAC, composer: ResidualComposer, test_policy: str, seed: int,
                     weights=None, *, axes: tuple[int, ...]):
    """The evaluated policy (``SacConfig.test_policy``): the composer with the actor's mean, or
    with its seeded samples (reseeded at each episode's step 0); the actor is the model's or
    ``weights`` (``SacConfig.test_actor``), acting on the residual's components ``axes``."""
    if test_policy == "mean":
        mean = deterministic_actor(model, weights)
        return residual_policy(composer, lambda f: embed_action(mean(f), axes))
    actor, reseed = sampled_actor(model, seed, weights)
    inner = residual_policy(composer, lambda f: embed_action(actor(f), axes))

    def policy(obs: np.ndarray, step: int) -> np.ndarray:
        if step == 0:
            reseed(obs)
        return inner(obs, step)
    return policy

