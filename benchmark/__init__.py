"""ResBench: a benchmark suite for residual reinforcement learning in robot manipulation."""

__version__ = "0.1.0"

from resbench.tasks import gym_registration as _gym_registration  # registers resbench/<id> in gym
