"""``benchmark bench …``: the suite's speed and cost measurements, as commands anyone can rerun.

- ``env-speed`` (``env_speed``): simulated seconds per wall-clock second of the block-insertion
  env against raw engine stepping of its own trajectory, per engine (+ ManiSkill3 for reference);
- ``eval-speed`` (``eval_speed``): evaluation episodes per second, one env running the seeds in
  turn against the batched evaluation over worker processes;
- ``hand-task`` (``hand_task``): a hand task's scripted teacher at each noise level, its env
  against raw stepping, and a still frame;
- ``ppo-cost`` (``ppo_cost``): one residual-PPO run's cost per task and engine, projected to a
  budget.

Each module holds the measurement and its printed table; ``cli`` holds the arguments and the
handlers, and imports a module when its command runs, so ``benchmark --help`` imports no torch
and no engine.
Every ``--json`` file is written atomically.
"""
