"""The robustness study: its perturbation set, where its policies come from, its evaluation
queue (resumable), its table and figure from records, and its command line."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from resbench import studies
from resbench.cell import Cell, resolve_cell
from resbench.cli import main
from resbench.provenance import code_identity
from resbench.results.records import SCHEMA, now_utc, record_path, write_json_atomic
from resbench.studies.analyses import robustness as rb
from resbench.studies.analyses.robustness_table import robustness_rows, write_tables
from resbench.studies.perturbations import (NOMINAL, PERTURBATIONS, PERTURBATION_SET_VERSION,
                                            perturbations_of)
from resbench.tasks.env import make_task_config

BI = "block-insertion-v1"
STUDY = studies.get_study("robustness")


# ----------------------------------------------------------------------------- the set
@pytest.mark.parametrize("task", sorted(PERTURBATIONS))
def test_every_perturbation_resolves_and_changes_the_task(task):
    ps = perturbations_of(task)
    assert ps[0].name == NOMINAL and not ps[0].task
    assert len({p.name for p in ps}) == len(ps)
    ids = {resolve_cell(Cell(task, "promp" if task == BI else "bc-dart", "sapien", 0,
                             overrides={"task": p.task} if p.task else {})).spec_id
           for p in ps}
    assert len(ids) == len(ps)            # each one another resolved task, nominal the default


def test_the_block_insertion_values_are_the_documented_multiples_of_the_defaults():
    base = make_task_config(BI)[1]
    by = {p.name: make_task_config(BI, p.task)[1] for p in perturbations_of(BI)}
    g = base.gains
    for name, k in (("stiffness-x0.5", 0.5), ("stiffness-x2", 2.0)):
        assert by[name].gains.translational_stiffness == k * g.translational_stiffness
        assert by[name].gains.rotational_stiffness == k * g.rotational_stiffness
    for name, k in (("joint-friction-x0.5", 0.5), ("joint-friction-x2", 2.0)):
        f = by[name].joint_friction
        assert np.allclose(f.viscous, np.multiply(k, base.joint_friction.viscous))
        assert np.allclose(f.coulomb, np.multiply(k, base.joint_friction.coulomb))
    assert by["payload+0.5kg"].peg_mass == base.peg_mass + 0.5
    assert by["payload+0.5kg"].peg_modelled_mass == base.peg_modelled_mass == 0.0
    assert [by[f"clearance-{c}mm"].clearance for c in ("0.5", "1", "3")] == [5e-4, 1e-3, 3e-3]
    assert by["obs-noise-3mm"].object_position_noise == 0.003
    assert PERTURBATION_SET_VERSION == 1


@pytest.mark.parametrize("task,mass", [("write-on-paper-v1", "pen_mass"),
                                       ("trigger-lever-v1", "bar_mass"),
                                       ("test-tube-rack-v1", "tube_mass")])
def test_the_hand_values_are_the_documented_multiples_of_the_defaults(task, mass):
    base = make_task_config(task)[1]
    by = {p.name: make_task_config(task, p.task)[1] for p in perturbations_of(task)}
    assert getattr(by["mass-x0.5"], mass) == pytest.approx(0.5 * getattr(base, mass))
    assert getattr(by["mass-x2"], mass) == pytest.approx(2 * getattr(base, mass))
    assert by["friction-x0.5"].friction == 0.5 * base.friction
    assert by["friction-x2"].friction == 2 * base.friction
    assert by["finger-drive-x2"].finger_drive_scale == 2.0


def test_the_promp_of_block_insertion_is_the_same_under_every_perturbation():
    """promp saves no policy: it is rebuilt under the perturbation, from demonstrations that
    must not depend on the perturbed fields."""
    from resbench.tasks.demos.block_insertion import generate_demos
    ref = generate_demos(make_task_config(BI)[1], 4, 0)
    for p in perturbations_of(BI):
        assert np.array_equal(generate_demos(make_task_config(BI, p.task)[1], 4, 0), ref), p.name


def test_an_unknown_task_names_the_tasks_that_have_a_set():
    with pytest.raises(KeyError, match="block-insertion-v1"):
        perturbations_of("lift-cube-v1")


# ----------------------------------------------------------------------------- the policies
def test_each_arm_comes_from_the_study_that_runs_it():
    src = {a.label: getattr(rb.source_study(a), "name", None) for a in STUDY.arms}
    assert src["block-insertion/promp"] == src["block-insertion/residual-variance-gate"] \
        == "block-insertion"
    assert src["write-on-paper/residual-ppo"] == src["write-on-paper/uncertainty-loss-ppo"] \
        == "uncertainty"
    assert src["write-on-paper/bc-dart"] is None
    on_pybullet = {s.name: [a.label for a in arms] for s, arms in rb._sources(STUDY, "pybullet")}
    assert on_pybullet == {"block-insertion": [a.label for a in STUDY.arms
                                               if a.task == BI]}
    on_sapien = {s.name: len(arms) for s, arms in rb._sources(STUDY, "sapien")}
    assert on_sapien == {"block-insertion": 4, "uncertainty": 2, rb.OWN_CELLS: 1}
    bi = next(s for s, _ in rb._sources(STUDY, "sapien") if s.name == "block-insertion")
    assert bi.seeds == (0, 1, 2, 3, 4) and bi.train_episodes == 50


# ----------------------------------------------------------------------------- records
def _record(rc, successes: list[bool], lateral: float = 1.0) -> dict:
    seeds = rc.protocol_obj.eval_seeds(rc.cell.seed)
    assert len(seeds) == len(successes)
    eps = [{"index": i, "seed": s, "success": ok, "return": 1.0, "length": 120,
            "metrics": {"pos_error_mm": 2.0 if ok else 30.0, "lateral_mm": lateral,
                        "depth_mm": 39.0 if ok else 10.0, "ori_error_deg": 0.1}}
           for i, (s, ok) in enumerate(zip(seeds, successes))]
    rate = sum(successes) / len(successes)
    return {"schema": SCHEMA, "status": "ok", **rc.to_dict(), "code": code_identity(),
            "engine": {"name": rc.cell.backend, "version": "test"}, "episodes": eps,
            "success_rate": rate, "curve": [{"train_episodes": 0, "success_rate": rate,
                                             "eval_episodes": len(eps)}],
            "extra": {}, "wall_time_s": 1.0, "created": now_utc(), "error": None}


N = 4
PROTOCOL = {"protocol": {"eval_episodes": N}}
OUTCOMES = {0: [True, True, False, False], 1: [True, False, False, False],
            2: [True, True, True, False]}


def _source(out: Path, seed: int, outcomes: list[bool]) -> dict:
    """A promp record of the block-insertion study on the protocol's 50 episodes, the first N
    ``outcomes`` (the ones the robustness evaluations of N episodes score), the rest failed."""
    rc = resolve_cell(Cell(BI, "promp", "sapien", seed))
    rec = _record(rc, outcomes + [False] * (50 - len(outcomes)))
    write_json_atomic(record_path(out / "block-insertion", rc.cell), rec)
    return rec


def _only_promp() -> studies.Study:
    return dataclasses.replace(STUDY, arms=(STUDY.arm("block-insertion/promp"),))


def test_the_queue_holds_one_evaluation_per_perturbation_and_skips_those_scored(tmp_path):
    src = _source(tmp_path, 0, OUTCOMES[0])
    dest = tmp_path / "robustness" / rb.EVALS
    policy_jobs, fixed = [], []
    rb.queue(src, perturbations_of(BI), dest, N, policy_jobs, fixed)
    assert not policy_jobs and len(fixed) == len(perturbations_of(BI))
    assert [rc.cell.overrides.get("task", {}) for rc, _ in fixed] == \
        [p.task for p in perturbations_of(BI)]
    assert all(rc.protocol["eval_episodes"] == N for rc, _ in fixed)
    rc, path = fixed[3]
    write_json_atomic(path, _record(rc, [True] * N))          # one of them scored before
    again = []
    rb.queue(src, perturbations_of(BI), dest, N, [], again)
    assert len(again) == len(fixed) - 1 and path not in {p for _, p in again}


def test_a_run_without_its_saved_policy_is_refused_with_what_to_do(tmp_path):
    rc = resolve_cell(Cell(BI, "residual-variance-gate", "sapien", 0, train_episodes=50))
    rec = _record(rc, [False] * 50)
    with pytest.raises(ValueError, match="saved policy"):
        rb.queue(rec, perturbations_of(BI), tmp_path, None, [], [])
    rec["extra"]["checkpoint"] = str(tmp_path / "gone")
    with pytest.raises(FileNotFoundError, match="not on this machine"):
        rb.queue(rec, perturbations_of(BI), tmp_path, None, [], [])


def _evals(out: Path, perturbed: dict[str, dict[int, list[bool]]]) -> None:
    """Evaluation records of promp: ``{perturbation: {seed: outcomes}}``."""
    by = {p.name: p for p in perturbations_of(BI)}
    for name, seeds in perturbed.items():
        for seed, outcomes in seeds.items():
            src = {"cell": {"task": BI, "method": "promp", "backend": "sapien", "seed": seed,
                            "overrides": {}}}
            rc = rb._fixed_cell(src, by[name], N)
            write_json_atomic(record_path(out / "robustness" / rb.EVALS, rc.cell),
                              _record(rc, outcomes, lateral=2.0 if name != NOMINAL else 1.0))


def test_the_table_pairs_each_perturbation_with_nominal_seed_by_seed(tmp_path):
    for seed, outcomes in OUTCOMES.items():
        _source(tmp_path, seed, outcomes)
    worse = {0: [True, False, False, False], 1: [False] * 4, 2: [True, True, False, False]}
    _evals(tmp_path, {NOMINAL: OUTCOMES, "clearance-0.5mm": worse,
                      "stiffness-x2": {0: [True] * 4, 1: [True] * 4}})
    rows, notes = robustness_rows(_only_promp(), tmp_path, "sapien", N, reps=500)
    by = {r["perturbation"]: r for r in rows}
    assert list(by) == [NOMINAL, "stiffness-x2", "clearance-0.5mm"]   # the set's order
    nom, clr, stf = by[NOMINAL], by["clearance-0.5mm"], by["stiffness-x2"]
    assert nom["per_seed"] == [0.5, 0.25, 0.75] and nom["iqm"] == pytest.approx(0.5)
    assert nom["matches_source"] == {"same": 3, "checked": 3}
    assert clr["drop"] == pytest.approx(-0.25) and clr["paired_seeds"] == [0, 1, 2]
    assert clr["drop_ci_low"] == pytest.approx(-0.25) == clr["drop_ci_high"]  # Δ the same
    assert stf["paired_seeds"] == [0, 1] and stf["drop"] == pytest.approx(0.625)
    assert clr["median_lateral_mm"] == 2.0 and nom["median_lateral_mm"] == 1.0
    assert not notes
    md, closing = write_tables(_only_promp(), studies.StudyRequest(
        backend="sapien", out=tmp_path, eval_episodes=N))
    assert "| block-insertion/promp | clearance-0.5mm | 3 |" in md
    assert "(= source record on 3/3 seeds)" in md and "-0.25" in md
    assert (tmp_path / "robustness" / f"table-sapien-{N}ep.json").is_file()
    assert (tmp_path / "robustness" / f"robustness-{N}ep.png").stat().st_size > 1000


def test_a_nominal_that_differs_from_its_source_record_is_shown(tmp_path):
    _source(tmp_path, 0, OUTCOMES[0])
    _evals(tmp_path, {NOMINAL: {0: [False, True, False, False]}})
    rows, _ = robustness_rows(_only_promp(), tmp_path, "sapien", N, reps=100)
    assert rows[0]["matches_source"] == {"same": 0, "checked": 1}


def test_the_table_without_evaluations_says_what_to_run(tmp_path):
    with pytest.raises(studies.MissingRecords, match="benchmark study robustness"):
        write_tables(_only_promp(), studies.StudyRequest(backend="sapien", out=tmp_path))


# ----------------------------------------------------------------------------- command line
@pytest.mark.parametrize("argv,words", [
    (["study", "block-insertion", "--backend", "sapien", "--eval-episodes", "5"],
     "--eval-episodes is for robustness"),
    (["study", "robustness", "--backend", "sapien", "--arms", "promp"],
     "not an arm of robustness"),
    (["study", "robustness", "--backend", "sapien", "--budget-steps", "100"],
     "--budget-steps does not apply")])
def test_bad_requests_are_one_line_errors(argv, words, capsys, tmp_path):
    assert main([*argv, "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert words in err and len(err.strip().splitlines()) == 1


@pytest.mark.slow
def test_promp_end_to_end_on_real_episodes(tmp_path):
    """The promp source cell run (50 episodes, pybullet, seed 0), then every perturbation
    scored on its first episode, resumed without rerunning anything, and tabled."""
    request = studies.StudyRequest(backend="pybullet", out=tmp_path, seeds=(0,),
                                   eval_episodes=1)
    t = rb.run_robustness(_only_promp(), request)
    assert t["evaluations"] == len(perturbations_of(BI))
    assert rb.run_robustness(_only_promp(), request)["evaluations"] == 0     # resumed
    rows, _ = robustness_rows(_only_promp(), tmp_path, "pybullet", 1, reps=100)
    assert len(rows) == len(perturbations_of(BI))
    assert rows[0]["matches_source"] == {"same": 1, "checked": 1}
