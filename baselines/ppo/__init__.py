"""Residual PPO over a BC prior (the ``residual-ppo``, ``uncertainty-loss-ppo`` and
``uncertainty-reward-ppo`` methods), on rsl-rl-lib.

- ``config``: ``ResidualPpoConfig``, the method's fields and defaults;
- ``algorithm``: ``UncertaintyLossPPO``, rsl_rl's PPO with the uncertainty loss term;
- ``runner``: the ``OnPolicyRunner`` config and the runner built from it;
- ``method``: ``ResidualPpoMethod``, the schedule and the training loop;
- ``checkpoint``: the resume state and the saved policy (``load_policy``).
"""
