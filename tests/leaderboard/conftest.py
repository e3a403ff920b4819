"""Fixtures of the leaderboard tests: synthetic records (``tests/benchmark/helpers.py``) and a
fake checkpoint (real safetensors + JSON), so most tests run in milliseconds."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmark"))
sys.path.insert(0, str(Path(__file__).resolve().parent))

import leaderboard_helpers as lh  # noqa: E402


@pytest.fixture
def promp_records():
    """Ok records of promp, seeds 0-3, 4 episodes each (scores 0.25, 0.5, 0.5, 0.75)."""
    return lh.records("promp", [(1, 0, 0, 0), (1, 1, 0, 0), (0, 1, 1, 0), (1, 1, 1, 0)])


@pytest.fixture
def learner_records():
    """Ok records of residual-always, seeds 0-3, budget 20, curve points at 0 and 10."""
    return lh.records("residual-always", [(1, 1, 1, 0), (1, 1, 1, 1), (0, 1, 1, 1), (1, 1, 0, 1)])


@pytest.fixture
def checkpoint(tmp_path, learner_records):
    """Seed → a checkpoint directory of that seed of ``learner_records``' configuration."""
    return lh.checkpoints(tmp_path / "ckpt", learner_records)
