"""Test-only reference for residual SAC's update: SB3's own update, against which
``ActorLossCritic`` and Adam's ``foreach`` step are tested (``test_sac.py``) and timed
(``experiments/bench_sac_update.py --sb3-update``)."""

from __future__ import annotations

from contextlib import contextmanager

from stable_baselines3 import SAC
from stable_baselines3.common.policies import ContinuousCritic

from resbench.baselines.sac.algorithm import ActorLossCritic


@contextmanager
def sb3_own_update(model: SAC):
    """For the duration, ``model`` updates as SB3 alone would: its critics compute the weight
    gradients of the actor's loss (``ContinuousCritic.forward``; patched on the class, so every
    model in this process) and its Adam optimizers step parameter by parameter (``foreach``
    off). The reference that ``ActorLossCritic`` and the ``foreach`` step are measured and
    tested against."""
    groups = [g for o in (model.actor.optimizer, model.critic.optimizer) for g in o.param_groups]
    own, foreach = ActorLossCritic.forward, [g["foreach"] for g in groups]
    ActorLossCritic.forward = ContinuousCritic.forward
    for g in groups:
        g["foreach"] = False
    try:
        yield
    finally:
        ActorLossCritic.forward = own
        for g, f in zip(groups, foreach):
            g["foreach"] = f
