"""The three steps of ``benchmark study NAME``, the same for every study: its analysis (where it
has one), its run, its report. Each calls the study's hook (``catalogue.Hooks``) where it has
one, else the common step (``run_and_score``, ``write_report``), so the command line only
dispatches.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from resbench.core.entry_points import load_entry_point
from resbench.studies.catalogue import Study
from resbench.studies.report import write_outputs
from resbench.studies.run import run_budget_steps, run_study
from resbench.studies.scoring import score_checkpoints
from resbench.sweeps.executors import LocalExecutor


class MissingRecords(FileNotFoundError):
    """The records a study's report needs are not there; the message says what to run."""


def _quiet(msg: str) -> None:
    """Say nothing."""


def _no_progress() -> None:
    """No progress display."""


@dataclass(frozen=True)
class StudyRequest:
    """What ``benchmark study NAME`` asks of a study, as its steps and hooks get it."""

    backend: str | None
    """The engine (a study with ``per_engine``: required); else the engines to train on
    (None: every engine of the study)."""
    out: Path | str
    """Root of the studies' records (``--out``)."""
    seeds: tuple[int, ...] | None = None
    """Root seeds (None: the study's)."""
    budget_steps: int | None = None
    """Env steps per run (None: the study's budget)."""
    workers: int = 1
    """Cells at once (``--workers``); checkpoint scoring uses at least 2."""
    reuse_stale: bool = False
    """Keep and share records made by other code (the sweep's rule)."""
    score_only: bool = False
    """Train nothing: score the saved checkpoints of the records there (``--score-checkpoints``)."""
    eval_episodes: int | None = None
    """Score on the first N of the protocol's held-out episodes (``--eval-episodes``; a study
    whose hooks take it, ``Hooks.eval_episodes``); None: the protocol's own (50)."""
    executor: Callable[[], object] | None = None
    """Makes the executor of the cells, when they are about to run (None: a local pool of
    ``workers``)."""
    progress: Callable[[], object] = _no_progress
    """Makes a progress display (a ``sweeps.progress.Progress``, or None) for one step."""
    say: Callable[[str], None] = _quiet
    """Where the steps' one-line messages go."""

    def make_executor(self):
        """The executor of the cells (``executor``'s, else a local pool of ``workers``)."""
        return LocalExecutor(self.workers) if self.executor is None else self.executor()


def analyse(study: Study, request: StudyRequest) -> str | None:
    """The study's analysis step (``hooks.analysis``): its markdown; None if it has none."""
    if study.hooks.analysis is None:
        return None
    return load_entry_point(study.hooks.analysis)(study, request)


def run(study: Study, request: StudyRequest) -> None:
    """Run the study: its ``hooks.run``, else ``run_and_score``."""
    hook = run_and_score if study.hooks.run is None else load_entry_point(study.hooks.run)
    hook(study, request)


def report(study: Study, request: StudyRequest) -> tuple[str, str | None]:
    """Write the study's outputs from the records there: ``(markdown, closing line or None)``,
    from its ``hooks.table``, else ``write_report``. Raises ``MissingRecords`` where a hook's
    report needs records that are not there."""
    hook = write_report if study.hooks.table is None else load_entry_point(study.hooks.table)
    return hook(study, request)


def run_and_score(study: Study, request: StudyRequest) -> None:
    """The common run: every arm's cells on ``request.backend`` (``run.run_study``; not with
    ``score_only``), then their saved checkpoints scored on the whole evaluation set
    (``scoring.score_checkpoints``)."""
    executor = request.make_executor()
    if not request.score_only:
        timing = run_study(study, request.backend, request.out, executor, seeds=request.seeds,
                           budget_steps=request.budget_steps, reuse_stale=request.reuse_stale,
                           progress=request.progress())
        shared = f", {len(timing['shared'])} runs shared with other studies" \
            if timing.get("shared") else ""
        request.say(f"study {study.name} on {request.backend}: {timing['wall_s'] / 60:.1f} min"
                    f"{shared}")
    t = score_checkpoints(study, request.backend, request.out,
                          workers=max(2, request.workers), progress=request.progress())
    request.say(f"checkpoints: {t['evaluations']} scored on the whole evaluation set in "
                f"{t['wall_s']:.0f} s")


def write_report(study: Study, request: StudyRequest) -> tuple[str, str | None]:
    """The common report: the table and figure of ``request.backend`` (``report.write_outputs``)
    of the run's budget (the study's own unless ``budget_steps`` asks for another)."""
    budget = request.budget_steps if request.budget_steps is not None \
        else run_budget_steps(study, None)
    root, md = write_outputs(study, request.backend, request.out, budget_steps=budget)
    return md, f"table and figure in {root}"
