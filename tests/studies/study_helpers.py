"""A toy study of two arms of fake cells (``fake_cells``), run as the real runner runs one."""

from __future__ import annotations

from fake_cells import fake_resolver
from resbench import studies
from resbench.sweeps.executors import LocalExecutor

TOY_SOURCE = studies.Source("a toy paper", "Table 1")

STUDY = studies.Study(
    "toy", "A toy study", finding="b beats a",
    arms=(studies.Arm("a", "t", "m", {"level": 0.2}, studies.Published(TOY_SOURCE, 0.3)),
          studies.Arm("b 2", "t", "m", {"level": 0.8}, studies.Published(TOY_SOURCE, 0.9))),
    baseline="a", seeds=(0, 1, 2), budget_steps=40)

FAKE = dict(cell_fn="fake_cells:scored_cell", resolver=fake_resolver, resolve_task=lambda t: t,
            episode_steps=lambda t: 10)
"""``run_study``'s keywords for fake cells: 10 env steps an episode."""


def run(tmp_path, study=STUDY, backend="pybullet", workers=2, **kw):
    return studies.run_study(study, backend, tmp_path, LocalExecutor(workers), **{**FAKE, **kw})


CALLS: list[tuple] = []
"""What the hooks below were called with, in order (a test clears it)."""


def analysis_hook(study, request):
    CALLS.append(("analysis", study.name, request.backend))
    return "analysis markdown"


def run_hook(study, request):
    CALLS.append(("run", study.name, request.backend, request.seeds, request.workers))
    request.say(f"{study.name}: ran")


def table_hook(study, request):
    CALLS.append(("table", study.name, request.backend))
    return "table markdown", f"{study.name}: table written"


HOOKED = studies.Study(
    "hooked", "A study of hooks only", STUDY.arms, finding="-", per_engine=False,
    hooks=studies.Hooks(analysis="study_helpers:analysis_hook", analysis_about="its toy analysis",
                        run="study_helpers:run_hook", table="study_helpers:table_hook"))
"""A study whose every step is a hook, spanning the engines (no ``--backend`` needed)."""
