"""rsl_rl's PPO plus the uncertainty loss term, by subclassing its documented seam ``PPO.update``.

    L = L_PPO − λ · (1/B) Σ_b σ(s_b) ‖c ⊙ tanh(μ_θ(s_b))‖₂

L_PPO is rsl_rl's clipped surrogate + value loss − entropy bonus (Schulman et al. 2017), the second
term ``resbench.baselines.residual.uncertainty.uncertainty_loss`` with σ(s) read from the rollout
storage's observation group ``sigma_key`` and c the residual scale. With λ = 0 the update equals
``PPO.update`` bit for bit (``tests/baselines/test_residual_ppo.py``), which pins the seam: the
test fails if upstream's update changes. Pinned to rsl-rl-lib 5.5.1.
"""

from __future__ import annotations

import torch
import torch.nn as nn
from rsl_rl.algorithms import PPO

from resbench.baselines.residual.uncertainty import uncertainty_loss


class UncertaintyLossPPO(PPO):
    """rsl_rl's PPO with the loss term −λ E_b[σ(s_b) ‖c ⊙ tanh(μ_θ(s_b))‖] (module docstring).

    Extra arguments (through the runner config's ``algorithm`` block): ``uncertainty_coef`` λ,
    ``residual_scale`` c (A,), ``sigma_key``, the observation group holding σ(s) (B, 1), and
    ``critic_learning_rate``: if given, the critic has its own Adam parameter group at this
    fixed step size and only the actor's follows the KL-adaptive schedule (upstream: one step
    size for both, so when a small exploration std drives the actor's step to the schedule's
    floor of 1e-5 the critic is frozen with it); None is upstream's single group.
    Feed-forward models only, one device, no RND / symmetry / mixed precision (refused)."""

    def __init__(self, actor, critic, storage, uncertainty_coef: float = 0.0,
                 residual_scale: list[float] | None = None, sigma_key: str = "sigma",
                 critic_learning_rate: float | None = None, **kwargs):
        for key in ("rnd_cfg", "symmetry_cfg", "multi_gpu_cfg"):
            if kwargs.get(key):
                raise ValueError(f"UncertaintyLossPPO does not support {key}")
        if kwargs.get("use_mixed_precision") or actor.is_recurrent or critic.is_recurrent:
            raise ValueError("UncertaintyLossPPO supports feed-forward models in full precision")
        super().__init__(actor, critic, storage, **kwargs)
        if residual_scale is None:
            raise ValueError("UncertaintyLossPPO needs residual_scale (one value per action)")
        self.uncertainty_coef = float(uncertainty_coef)
        self.residual_scale = torch.as_tensor(residual_scale, dtype=torch.float32,
                                              device=self.device)
        self.sigma_key = sigma_key
        self.critic_learning_rate = None if critic_learning_rate is None \
            else float(critic_learning_rate)
        if self.critic_learning_rate is not None:
            # two parameter groups: the actor's follows the KL schedule, the critic's is fixed
            self.optimizer = type(self.optimizer)([
                {"params": list(self.actor.parameters()), "lr": self.learning_rate},
                {"params": list(self.critic.parameters()), "lr": self.critic_learning_rate}])

    def update(self) -> dict[str, float]:
        """``PPO.update`` (feed-forward branch) with the uncertainty term added to the loss."""
        sums = {"value": 0.0, "surrogate": 0.0, "entropy": 0.0, "uncertainty": 0.0}
        for batch in self.storage.mini_batch_generator(self.num_mini_batches,
                                                       self.num_learning_epochs):
            if self.normalize_advantage_per_mini_batch:
                with torch.no_grad():
                    batch.advantages = (batch.advantages - batch.advantages.mean()) / (
                        batch.advantages.std() + 1e-8)
            self.actor(batch.observations, masks=batch.masks,
                       hidden_state=batch.hidden_states[0], stochastic_output=True)
            log_prob = self.actor.get_output_log_prob(batch.actions)
            values = self.critic(batch.observations, masks=batch.masks,
                                 hidden_state=batch.hidden_states[1])
            dist_params = self.actor.output_distribution_params
            entropy = self.actor.output_entropy
            if self.desired_kl is not None and self.schedule == "adaptive":
                self._adapt_learning_rate(batch.old_distribution_params, dist_params)
            # PPO's clipped surrogate and value losses (Schulman et al. 2017), as upstream
            ratio = torch.exp(log_prob - torch.squeeze(batch.old_actions_log_prob))
            adv = torch.squeeze(batch.advantages)
            surrogate_loss = torch.max(-adv * ratio, -adv * torch.clamp(
                ratio, 1.0 - self.clip_param, 1.0 + self.clip_param)).mean()
            if self.use_clipped_value_loss:
                value_clipped = batch.values + (values - batch.values).clamp(-self.clip_param,
                                                                             self.clip_param)
                value_loss = torch.max((values - batch.returns).pow(2),
                                       (value_clipped - batch.returns).pow(2)).mean()
            else:
                value_loss = (batch.returns - values).pow(2).mean()
            loss = surrogate_loss + self.value_loss_coef * value_loss \
                - self.entropy_coef * entropy.mean()
            # the uncertainty term: L_σ = −λ (1/B) Σ_b σ(s_b) ‖c ⊙ tanh(μ_θ(s_b))‖
            residual_mean = self.residual_scale * torch.tanh(self.actor.output_mean)
            unc = uncertainty_loss(batch.observations[self.sigma_key], residual_mean)
            loss = loss + self.uncertainty_coef * unc

            self.optimizer.zero_grad()
            loss.backward()
            nn.utils.clip_grad_norm_(self.actor.parameters(), self.max_grad_norm)
            nn.utils.clip_grad_norm_(self.critic.parameters(), self.max_grad_norm)
            self.optimizer.step()
            for k, v in (("value", value_loss), ("surrogate", surrogate_loss),
                         ("entropy", entropy.mean()), ("uncertainty", unc)):
                sums[k] += v.item()
        obs = self.storage.observations.flatten(0, 1)
        self.actor.update_normalization(obs)
        self.critic.update_normalization(obs)
        self.storage.clear()
        n = self.num_learning_epochs * self.num_mini_batches
        return {k: v / n for k, v in sums.items()}

    def _adapt_learning_rate(self, old_params, new_params) -> None:
        """rsl_rl's adaptive schedule: lr ÷ 1.5 if KL > 2 KL*, × 1.5 if KL < KL* / 2."""
        with torch.inference_mode():
            kl_mean = torch.mean(self.actor.get_kl_divergence(old_params, new_params))
            if kl_mean > self.desired_kl * 2.0:
                self.learning_rate = max(1e-5, self.learning_rate / 1.5)
            elif kl_mean < self.desired_kl / 2.0 and kl_mean > 0.0:
                self.learning_rate = min(1e-2, self.learning_rate * 1.5)
            groups = self.optimizer.param_groups
            for group in groups[:1] if self.critic_learning_rate is not None else groups:
                group["lr"] = self.learning_rate
