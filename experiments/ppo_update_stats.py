"""Per-update statistics of a residual-PPO run: why the residual does (not) move off its prior.

Runs ``benchmark run TASK METHOD ...`` (all its arguments are passed on) and prints, every
``--every`` PPO updates: the mean reward per env step of the rollout, the critic's explained
variance of the rollout's returns (before the update), the value loss, the KL(old ‖ new) of
the update's last minibatch, the Adam step sizes (actor; critic when it has its own) and the
action std. rsl_rl computes the KL inside ``PPO.update`` (its adaptive schedule); this script
records it by wrapping ``MLPModel.get_kl_divergence`` and the two ``update`` methods, in this
process only (a diagnostic, not part of any method).

    python experiments/ppo_update_stats.py [--every 5] run write-on-paper residual-ppo \\
        --backend sapien --seeds 100 --train-episodes 556 --out runs/ppo-stats \\
        --set method.critic_learning_rate=0.001
"""

from __future__ import annotations

import sys


def install(every: int) -> None:
    from rsl_rl.algorithms import ppo as ppo_mod
    from rsl_rl.models import mlp_model

    from resbench.baselines.ppo.algorithm import UncertaintyLossPPO

    kls: list[float] = []
    count = [0]
    kl_of = mlp_model.MLPModel.get_kl_divergence

    def get_kl_divergence(self, old, new):
        kl = kl_of(self, old, new)
        kls.append(float(kl.mean()))
        return kl
    mlp_model.MLPModel.get_kl_divergence = get_kl_divergence

    def wrap(update):
        def logged(self, *args, **kwargs):
            st = self.storage
            ret, val = st.returns.flatten(), st.values.flatten()
            ev = 1.0 - float((ret - val).var() / ret.var().clamp_min(1e-8))
            reward = float(st.rewards.mean())
            out = update(self, *args, **kwargs)
            count[0] += 1
            last = kls[-1] if kls else float("nan")
            kls.clear()
            if count[0] % every == 0:
                lrs = ", ".join(f"{g['lr']:.1e}" for g in self.optimizer.param_groups)
                vloss = out.get("value", out.get("value_function", float("nan")))
                print(f"update {count[0]:4d}  reward/step {reward:6.3f}  EV {ev:6.3f}  "
                      f"value loss {vloss:8.3f}  KL {last:.4f}  lr [{lrs}]  std "
                      f"{self.actor.distribution.std_param.mean().item():.4f}", flush=True)
            return out
        return logged
    ppo_mod.PPO.update = wrap(ppo_mod.PPO.update)
    UncertaintyLossPPO.update = wrap(UncertaintyLossPPO.update)


def main() -> int:
    argv = sys.argv[1:]
    every = 5
    if argv[:1] == ["--every"]:
        every, argv = int(argv[1]), argv[2:]
    install(every)
    from resbench.cli import main as benchmark
    return benchmark(argv)


if __name__ == "__main__":       # env workers are spawned: they import this file, not run it
    sys.exit(main())
