"""Utilities every layer shares: atomic file writes (``atomic``), strict typed configs
(``config``) and ``"module:attr"`` entry points (``entry_points``).

Nothing here knows a task, an engine or a learner, and nothing here imports more than the
standard library, so ``resbench.tasks``, ``resbench.baselines``, the benchmark and the
leaderboard all import it without reaching into one another.
"""
