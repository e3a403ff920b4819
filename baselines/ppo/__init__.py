"""Residual PPO over a BC prior (the ``residual-ppo``, ``uncertainty-loss-ppo`` and
``uncertainty-reward-ppo`` methods), on rsl-rl-lib.

- ``config``: ``ResidualPpoConfig``, the method's fields and defaults;
- ``algorithm``: ``UncertaintyLossPPO``, rsl_rl's PPO with the uncertainty loss term;
- ``runner``: the ``OnPolicyRunner`` config and the runner built from it;
- ``method``: ``ResidualPpoMethod``, the schedule and the training loop;
- ``checkpoint``: the resume state and the saved policy (``load_policy``).
"""

import os

# rsl_rl.runners imports GitPython (its logger stores the repository's diff beside a log_dir),
# and GitPython refuses to import where no `git` executable is on PATH — as in the Docker image.
# The runs here log nowhere (log_dir None), so no git is needed: let GitPython import quietly.
os.environ.setdefault("GIT_PYTHON_REFRESH", "quiet")
