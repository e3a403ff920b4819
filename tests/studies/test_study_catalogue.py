"""The catalogue (``resbench.studies.catalogue``): every study resolves against the real
registries, its published numbers are numbers with a source, its finding reads as the reference
study's words, and its hooks load."""

from __future__ import annotations

import pytest

from resbench import studies
from resbench.baselines.methods import resolve_method
from resbench.cell import Cell, resolve_cell
from resbench.core.entry_points import load_entry_point


@pytest.mark.parametrize("name", sorted(studies.STUDIES))
def test_every_registered_study_resolves_with_the_real_registries(name):
    study = studies.STUDIES[name]
    assert study.baseline is None or study.arm(study.baseline)
    sweeps = studies.study_sweeps(study, "sapien", study.seeds)
    assert sorted(lab for labels, _ in sweeps for lab in labels) == \
        sorted(a.label for a in study.arms)
    for labels, spec in sweeps:
        for method in spec.methods:
            budget = spec.train_episodes if resolve_method(method).learns else 0
            rc = resolve_cell(Cell(task=spec.tasks[0], method=method, backend="sapien", seed=0,
                                   train_episodes=budget,
                                   overrides=dict(spec.overrides)))
            assert rc.method["name"] == method
        T = studies.task_episode_steps(spec.tasks[0])
        if study.train_episodes is not None:
            assert spec.train_episodes == study.train_episodes
        else:
            assert spec.train_episodes * T >= study.budget_steps > (spec.train_episodes - 1) * T


FINDINGS = {
    "noise": "success falls with the noise: trigger-lever 36.1 / 22.4 / 12.4 %, test-tube-rack "
             "24.8 / 18.3 / 3.8 % at noise 0.005 / 0.01 / 0.02",
    "size": "the prior on 10 episodes gives the best residual (no numbers in the text)",
    "quality": "highest ≈ lowest > middle > random (no numbers in the text)",
    "fit": "better with more epochs, flat after about 150 (no numbers in the text)",
    "consistency": "consistency 10 gives the best residual; the best consistency prior 73.8 % "
                   "against 68.1 % for the prior on all data; subset similarities 0.9152 "
                   "(consistency (reward) 50) / 0.9406 (reward 10) / 0.9639 (consistency 10)",
    "block-insertion": "at 50 training episodes: ProMP only 0 %, always-on residual 20–30 %, "
                       "distance gate 0 %, variance gate 60–80 %",
    "uncertainty": "uncertainty-loss 83.6 % > uncertainty-reward 80.1 % > residual PPO 78.6 %",
    "uncertainty-strong": "uncertainty-loss 83.6 % > uncertainty-reward 80.1 % > residual PPO "
                          "78.6 % (study 6 asks it from a bc-dart prior that alone succeeds on "
                          "18–46 %; this study from study 5's 'all 500' prior)",
}
"""Each study's finding as the tables printed it when the numbers were written into the text
by hand."""


@pytest.mark.parametrize("name", sorted(FINDINGS))
def test_a_findings_numbers_come_from_its_arms_and_read_as_before(name):
    assert studies.STUDIES[name].published_finding == FINDINGS[name]


def test_published_numbers_are_numbers_with_their_source():
    pub = [(s, a) for s in studies.STUDIES.values() for a in s.arms if a.published is not None]
    # noise, consistency, seed study, Table 3 (study 6 from both priors), gates
    assert len(pub) == 6 + 4 + 4 + 3 + 3 + 2
    for study, arm in pub:
        p = arm.published
        assert p.source.paper and p.source.where, (study.name, arm.label)
        assert p.success is not None or p.similarity is not None
        for v in (p.success if isinstance(p.success, tuple) else (p.success,)):
            assert v is None or 0.0 <= v <= 1.0
    t3 = studies.STUDIES["uncertainty"].arm("uncertainty-loss-ppo").published
    assert (t3.success, t3.source.where) == (0.836, "Table 3 (study 6)")
    assert studies.STUDIES["consistency"].arm("consistency 10").published.similarity == 0.9639


def test_every_hook_loads():
    hooks = [(s.name, h) for s in studies.STUDIES.values()
             for h in (s.hooks.analysis, s.hooks.run, s.hooks.table) if h is not None]
    assert {n for n, _ in hooks} == {"consistency", "transfer", "block-insertion",
                                     "robustness", "gate-sensitivity"}
    for name, hook in hooks:
        assert callable(load_entry_point(hook)), (name, hook)
    for s in studies.STUDIES.values():
        assert (s.hooks.analysis is None) == (s.hooks.analysis_about is None)


def test_the_transfer_study_is_the_block_insertion_gates():
    transfer, bi = studies.get_study("transfer"), studies.get_study("block-insertion")
    assert transfer.arms == tuple(bi.arm(m) for m in studies.TRANSFER_METHODS)
    assert (transfer.cells_of, transfer.per_engine) == (bi.name, False)
    assert (transfer.seeds, transfer.train_episodes, transfer.backends) == \
        (bi.seeds, bi.train_episodes, bi.backends)
    assert [s.name for s in studies.listed()] == [n for n in studies.STUDIES if n != "transfer"]


def test_the_studies_own_shared_arms_resolve_to_one_spec():
    """quality's "random 50" is size's, fit's "150 epochs" quality's "highest 50": the claim of
    ``resbench.studies.run``'s docstring, with the real registries."""
    def spec(study, label):
        arm = studies.STUDIES[study].arm(label)
        return resolve_cell(Cell(task=arm.task, method=arm.method, backend="sapien", seed=0,
                                 train_episodes=2223,
                                 overrides={"method": arm.method_overrides})).spec_hash
    assert spec("quality", "random 50") == spec("size", "random 50")
    assert spec("fit", "150 epochs") == spec("quality", "highest 50")


def test_the_gate_sweep_at_the_default_thresholds_is_the_block_insertion_study_s_runs():
    """gate-sensitivity's 5 cm and 3 mm arms resolve to the block-insertion study's cells (so
    ``run.share_identical_cells`` copies those records instead of training again); the other
    thresholds do not."""
    def spec(study, label, m=None):
        arm = studies.STUDIES[study].arm(label)
        return resolve_cell(Cell(task=arm.task, method=arm.method, backend="sapien", seed=0,
                                 train_episodes=50,
                                 overrides={"method": arm.method_overrides})).spec_id
    gs = "gate-sensitivity"
    assert spec(gs, "distance 5 cm") == spec("block-insertion", "residual-distance-gate")
    assert spec(gs, "variance 3 mm") == spec("block-insertion", "residual-variance-gate")
    assert spec(gs, "distance 2 cm") != spec(gs, "distance 5 cm")
    assert spec(gs, "variance 10 mm") != spec(gs, "variance 3 mm")
    assert spec("fit", "100 epochs") != spec("quality", "highest 50")


def test_importing_the_studies_loads_no_engine_torch_or_plotting():
    import subprocess
    import sys
    code = ("import sys\n"
            "from resbench import studies, cli\n"
            "try:\n"
            "    cli.main(['study', '--help'])\n"
            "except SystemExit:\n"
            "    pass\n"
            "heavy = ('torch', 'pybullet', 'sapien', 'sklearn', 'matplotlib', 'h5py')\n"
            "loaded = [m for m in heavy if m in sys.modules]\n"
            "assert not loaded, loaded\n")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                            timeout=120)
    assert result.returncode == 0, result.stderr
