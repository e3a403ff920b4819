"""Which of a study's records belong to an arm; where and under which key its checkpoint
scores are filed."""

from __future__ import annotations

from pathlib import Path

from resbench.studies.catalogue import Arm

CHECKPOINT_EVALS = "-checkpoint-evals"
"""Suffix of the folder beside a study's records where its checkpoints' evaluation records and
scores live (``checkpoint_dir_of``); no study's records are read from such a folder."""


def checkpoint_dir_of(name: str, out: Path | str) -> Path:
    """Where the study named ``name`` keeps its checkpoints' evaluation records and scores:
    beside its records (``out/NAME-checkpoint-evals``), so its tables never read them as
    cells."""
    return Path(out) / f"{name}{CHECKPOINT_EVALS}"


def scores_file(name: str, backend: str, out: Path | str) -> Path:
    """``scores-BACKEND.json`` of the study named ``name`` (beside its checkpoints' evaluation
    records)."""
    return checkpoint_dir_of(name, out) / f"scores-{backend}.json"


def records_of_arm(arm: Arm, backend: str, records: list[dict]) -> list[dict]:
    """Every record of ``arm`` on ``backend`` (its method and method overrides), whatever its
    budget, by seed."""
    want = {"method": arm.method_overrides} if arm.method_overrides else {}
    return sorted((r for r in records if r["cell"]["backend"] == backend
                   and r["cell"]["method"] == arm.method and r["cell"]["task"] == arm.task
                   and r["cell"].get("overrides", {}) == want),
                  key=lambda r: r["cell"]["seed"])


def arm_records(arm: Arm, backend: str, records: list[dict],
                train_episodes: int | None = None) -> list[dict]:
    """The records of ``arm`` on ``backend`` (its method and method overrides), by seed; with
    ``train_episodes``, those of that budget only (a study run with ``--budget-steps`` beside
    the full one leaves both in its folder) and those of 0 training episodes: a method that does
    not learn (``promp``) runs with 0 whatever the study's budget. Two records of one seed raise
    ``ValueError``: a score over them would count that seed twice."""
    recs = [r for r in records_of_arm(arm, backend, records)
            if train_episodes is None or r["cell"]["train_episodes"] in (train_episodes, 0)]
    seeds = [r["cell"]["seed"] for r in recs]
    twice = sorted({s for s in seeds if seeds.count(s) > 1})
    if twice:
        budgets = sorted({r["cell"]["train_episodes"] for r in recs if r["cell"]["seed"] in twice})
        raise ValueError(f"{arm.label} on {backend}: more than one record of seed(s) {twice} "
                         f"(training episodes {budgets}); score one budget at a time "
                         f"(--budget-steps), or move the other records out of the study's folder")
    return recs


def record_key(rec: dict) -> str:
    """The key of a record's entry in ``scores-BACKEND.json``:
    ``seed<seed>-<key_hash>-<spec_hash[:12]>``."""
    return f"seed{rec['cell']['seed']}-{rec['cell']['key_hash']}-{rec['spec_hash'][:12]}"
