"""Residual SAC (the ``residual-always``, ``residual-distance-gate`` and ``residual-variance-gate``
methods): stable-baselines3's SAC learning the residual of the ProMP.

- ``config``: ``SacConfig``, the method's fields and defaults;
- ``buffers``: the semi-MDP's replay buffer (per-transition γᵏ) and n-step transitions;
- ``algorithm``: SB3's critics and policy as subclassed here, the model as built, the burn-in;
- ``actors``: the tracked test actors and the test policy;
- ``method``: ``ResidualSacMethod``, the training loop;
- ``checkpoint``: the resumable checkpoint and the saved policy (``load_policy``).
"""
