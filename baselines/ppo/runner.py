"""Residual PPO's glue to rsl-rl-lib: the ``OnPolicyRunner`` train config of a
``ResidualPpoConfig`` (rsl-rl-lib 5.5.1 layout) and the runner built from it."""

from __future__ import annotations

import contextlib
import io

import torch
from rsl_rl.env import VecEnv
from rsl_rl.runners import OnPolicyRunner

from resbench.baselines.ppo.config import ResidualPpoConfig


def actor_cfg(c: ResidualPpoConfig) -> dict:
    """The rsl_rl ``MLPModel`` config of the actor (the critic's is this without the
    distribution)."""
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
        algorithm.update({"class_name": "resbench.baselines.ppo.algorithm:UncertaintyLossPPO",
                          "uncertainty_coef": c.uncertainty_loss_coef,
                          "residual_scale": c.scale_vector(act_dim).tolist(),
                          "critic_learning_rate": c.critic_learning_rate or None})
    critic = {k: v for k, v in actor_cfg(c).items() if k != "distribution_cfg"}
    return {"num_steps_per_env": c.num_steps_per_env, "save_interval": 10 ** 9,
            "obs_groups": {"actor": ["policy"], "critic": ["policy"]},
            "actor": actor_cfg(c), "critic": critic, "algorithm": algorithm,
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
