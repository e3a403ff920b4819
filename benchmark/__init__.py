"""ResBench: a benchmark suite for residual reinforcement learning in robot manipulation."""

__version__ = "0.1.0"
