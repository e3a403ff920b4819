"""Residual SAC's parts of stable-baselines3: the critics and the policy class it is built with,
the model as the method builds it, and the critic burn-in's hold on the actor.

SB3's ``SAC.train`` is the update; these subclass its documented seams (``ContinuousCritic``,
``SACPolicy.make_critic``) and change no value of it (tested against SB3's own update,
``tests/baselines/sac_reference.py``).
"""

from __future__ import annotations

import copy
from contextlib import contextmanager

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3 import SAC
from stable_baselines3.common.logger import Logger
from stable_baselines3.common.policies import ContinuousCritic
from stable_baselines3.common.preprocessing import get_action_dim
from stable_baselines3.sac.policies import SACPolicy

from resbench.baselines.residual.promp_composition import FEATURE_DIM
from resbench.baselines.sac.buffers import SmdpReplayBuffer
from resbench.baselines.sac.config import SacConfig


class ActorLossCritic(ContinuousCritic):
    """SB3's critic, whose weights take no gradient from the actor's loss.

    SB3's ``SAC.train`` backpropagates the actor's loss ``α log π − min_j Q_j(s, a_π)`` through
    the critics to ``a_π``, and autograd also computes the critics' weight gradients on the way,
    which nothing uses: the actor's optimizer steps only the actor, and the critic's next update
    zeroes them before its own backward pass. A forward pass whose ``actions`` require gradient
    (that call, and only it: the critic's own loss uses the buffer's actions, the target runs
    under ``no_grad``) therefore runs with the weights' ``requires_grad`` off, which skips those
    products. Every value and every update is the same bits (tested); with Adam's ``foreach``
    step (``build_model``), SB3's own update takes 1.10× as long idle (``python
    experiments/bench_sac_update.py --widths 256 --sb3-update``: 14.7 against 13.4 ms)."""

    def forward(self, obs: torch.Tensor, actions: torch.Tensor) -> tuple[torch.Tensor, ...]:
        if not (torch.is_grad_enabled() and actions.requires_grad):
            return super().forward(obs, actions)
        weights = [p for p in self.parameters() if p.requires_grad]
        for p in weights:
            p.requires_grad_(False)
        try:
            return super().forward(obs, actions)
        finally:
            for p in weights:
                p.requires_grad_(True)


class RegularizedCritic(ActorLossCritic):
    """SB3's critic with each hidden layer ``Linear → Dropout → LayerNorm → ReLU`` (DroQ's
    order), the output layer plain; everything else (features, n critics, forward) is SB3's."""

    def __init__(self, observation_space, action_space, net_arch: list[int],
                 features_extractor, features_dim: int, activation_fn=torch.nn.ReLU,
                 normalize_images: bool = True, n_critics: int = 2,
                 share_features_extractor: bool = True, dropout: float = 0.0,
                 layer_norm: bool = False):
        super().__init__(observation_space, action_space, net_arch, features_extractor,
                         features_dim, activation_fn, normalize_images, n_critics,
                         share_features_extractor)
        in_dim = features_dim + get_action_dim(self.action_space)
        act = activation_fn
        self.q_networks = []
        for idx in range(self.n_critics):
            layers, d = [], in_dim
            for width in net_arch:
                layers.append(torch.nn.Linear(d, width))
                if dropout > 0:
                    layers.append(torch.nn.Dropout(dropout))
                if layer_norm:
                    layers.append(torch.nn.LayerNorm(width))
                layers.append(act())
                d = width
            layers.append(torch.nn.Linear(d, 1))
            q_net = torch.nn.Sequential(*layers)
            self.add_module(f"qf{idx}", q_net)      # replaces SB3's plain qf{idx}
            self.q_networks.append(q_net)


class RegularizedSacPolicy(SACPolicy):
    """SB3's ``MlpPolicy`` for SAC whose critics are :class:`RegularizedCritic` when dropout or
    layer norm is asked for, else :class:`ActorLossCritic` (SB3's critic, built with the same
    draws of torch's generator, so the same initial weights as ``MlpPolicy``)."""

    def __init__(self, *args, critic_dropout: float = 0.0, critic_layer_norm: bool = False,
                 **kwargs):
        self._critic_reg = {"dropout": critic_dropout, "layer_norm": critic_layer_norm}
        super().__init__(*args, **kwargs)

    def make_critic(self, features_extractor=None) -> ContinuousCritic:
        critic_kwargs = self._update_features_extractor(self.critic_kwargs, features_extractor)
        if self._critic_reg["dropout"] > 0 or self._critic_reg["layer_norm"]:
            return RegularizedCritic(**critic_kwargs, **self._critic_reg).to(self.device)
        return ActorLossCritic(**critic_kwargs).to(self.device)


class _SpacesOnly(gym.Env):
    """Carries the residual's spaces to SB3's constructor; never stepped."""

    def __init__(self, observation_space: gym.spaces.Space, action_space: gym.spaces.Space):
        self.observation_space, self.action_space = observation_space, action_space

    def reset(self, *, seed=None, options=None):
        raise RuntimeError("_SpacesOnly is not an environment")

    def step(self, action):
        raise RuntimeError("_SpacesOnly is not an environment")


def build_model(config: SacConfig, seed: int) -> SAC:
    """The SAC model of ``config`` (seeded with ``seed``): SB3's SAC with the residual's spaces,
    ``RegularizedSacPolicy``, ``SmdpReplayBuffer`` and no logging, its actor scaled to start as
    the ProMP (``SacConfig.init_mean_scale``, ``init_log_std``)."""
    c = config
    dim = FEATURE_DIM if c.last_action_feature else FEATURE_DIM - 6
    obs_space = gym.spaces.Box(-np.inf, np.inf, (dim,), np.float32)
    act_space = gym.spaces.Box(-1.0, 1.0, (len(c.axes),), np.float32)
    # Adam's multi-tensor (``foreach``) step: the same arithmetic as its per-parameter loop,
    # the same bits (tested), in fewer calls (see ``ActorLossCritic`` for the gain).
    policy_kwargs = {"net_arch": list(c.net_arch), "n_critics": c.n_critics,
                     "critic_dropout": c.critic_dropout,
                     "critic_layer_norm": c.critic_layer_norm,
                     "optimizer_kwargs": {"foreach": True}}
    model = SAC(RegularizedSacPolicy,
                _SpacesOnly(obs_space, act_space),
                learning_rate=c.learning_rate, buffer_size=c.buffer_size,
                batch_size=c.batch_size, tau=c.tau, gamma=c.gamma, ent_coef=c.sb3_ent_coef,
                target_entropy=float(c.target_entropy_per_dim * act_space.shape[0]),
                replay_buffer_class=SmdpReplayBuffer,
                replay_buffer_kwargs={"handle_timeout_termination": False},
                policy_kwargs=policy_kwargs, seed=seed, device="cpu",
                verbose=0)
    model.set_logger(Logger(folder=None, output_formats=[]))
    with torch.no_grad():  # start as the ProMP, with small exploration (see the config)
        model.actor.mu.weight.mul_(c.init_mean_scale)
        model.actor.mu.bias.mul_(c.init_mean_scale)
        model.actor.log_std.bias.fill_(c.init_log_std)
    assert model.replay_buffer.n_envs == 1
    return model

# -- train ---------------------------------------------------------------------------------

@contextmanager
def actor_held(model: SAC):
    """Run SB3's update with the actor and α unchanged (``SacConfig.actor_burn_in``): their
    weights and optimizer states are put back afterwards, so only the critics (and their
    targets) move."""
    held = [copy.deepcopy(model.actor.state_dict()),
            copy.deepcopy(model.actor.optimizer.state_dict())]
    if model.log_ent_coef is not None:
        held += [model.log_ent_coef.detach().clone(),
                 copy.deepcopy(model.ent_coef_optimizer.state_dict())]
    try:
        yield
    finally:
        model.actor.load_state_dict(held[0])
        model.actor.optimizer.load_state_dict(held[1])
        if model.log_ent_coef is not None:
            with torch.no_grad():
                model.log_ent_coef.copy_(held[2])
            model.ent_coef_optimizer.load_state_dict(held[3])

