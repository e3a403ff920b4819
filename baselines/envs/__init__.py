"""The suite's envs stepped together, for learners that train on many at once.

- ``batch``: ``EnvBatch`` (envs in this process) and ``WorkerPool`` (envs in worker processes),
  numpy only, no torch;
- ``rsl_vec_env``: ``TaskVecEnv``, rsl_rl's ``VecEnv`` over either.
"""
