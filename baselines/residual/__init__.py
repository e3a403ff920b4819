"""Residual composition: how a learned residual is added to a base policy, and when.

- ``gates``: when the residual acts on the ProMP (β ∈ {0, 1}; ``make_gate``);
- ``promp_composition``: the ProMP's set-point plus a bounded residual, the residual's features;
- ``semi_mdp``: ``ResidualEnv``, the ProMP residual's semi-MDP (one step per gated decision);
- ``bc_composition``: a BC prior plus a bounded residual (``ResidualVecEnv``, ``ResidualPolicy``);
- ``uncertainty``: σ(s), the prior's distance to its demonstrations, and its loss / reward terms.
"""
