"""A study's table (``resbench.studies.report``): one budget at a time, each seed once, the
records it left out named; a fixed method's records in every budget's table."""

from __future__ import annotations

import dataclasses

import pytest

from fake_cells import fake_resolver
from resbench import studies
from resbench.results.tables import load_cells
from study_helpers import STUDY, run


def test_a_table_scores_one_budget_and_says_which_records_it_left_out(tmp_path):
    """A quick run (``--budget-steps 20``) beside the full one leaves both budgets' records in
    the study's folder: each table is of one budget, each seed once, the others named."""
    run(tmp_path, workers=1, budget_steps=20)
    run(tmp_path, workers=1)
    for budget, episodes in ((None, 4), (40, 4), (20, 2)):
        rows, notes = studies.study_table(STUDY, "pybullet", tmp_path, budget_steps=budget,
                                          episode_steps=lambda t: 10)
        assert [r["seeds"] for r in rows] == [[0, 1, 2]] * 2
        assert {r["train_episodes"] for r in rows} == {episodes}
        assert {r["env_steps"] for r in rows} == {10 * episodes}
        other = 6 - episodes
        assert notes == [f"{arm.label}: left out 3 records of another budget (training episodes "
                         f"[{other}], this table's {episodes}; --budget-steps tables them)"
                         for arm in STUDY.arms]
    rows, notes = studies.study_table(STUDY, "pybullet", tmp_path, budget_steps=30,
                                      episode_steps=lambda t: 10)
    assert rows == [] and notes[-1] == "b 2: no records on pybullet of 3 training episodes"
    records, _ = load_cells(tmp_path / STUDY.name)
    with pytest.raises(ValueError, match=r"seed\(s\) \[0, 1, 2\] \(training episodes \[2, 4\]\)"):
        studies.arm_records(STUDY.arm("a"), "pybullet", records)      # both budgets: refused


def test_a_fixed_methods_records_are_in_every_budgets_table(tmp_path):
    """A method that does not learn (``promp``) runs with 0 training episodes whatever the
    study's budget (``resolve_cell``): its records belong in the table of every budget."""
    def resolver(cell, task_config=None):
        if cell.method == "fixed":
            cell = dataclasses.replace(cell, train_episodes=0)
        return fake_resolver(cell, task_config)

    study = studies.Study("fx", "x", finding="-",
                          arms=(studies.Arm("f", "t", "fixed", {"level": 0.1}),
                                studies.Arm("a", "t", "m", {"level": 0.2})),
                          baseline="f", seeds=(0, 1), budget_steps=40)
    run(tmp_path, study, workers=1, resolver=resolver)
    for budget in (None, 40):
        rows, notes = studies.study_table(study, "pybullet", tmp_path, budget_steps=budget,
                                          episode_steps=lambda t: 10)
        assert [(r["arm"], r["train_episodes"], r["seeds"]) for r in rows] == [
            ("f", 0, [0, 1]), ("a", 4, [0, 1])] and notes == []


def test_the_markdown_and_json_carry_the_published_numbers_as_before(tmp_path):
    """The published column renders an arm's number (a range as low–high), the header the
    study's finding with its numbers written in; the JSON keeps the number alone."""
    import json
    ranged = dataclasses.replace(STUDY, finding="a at {success[a]:.0f} %", arms=(
        dataclasses.replace(STUDY.arms[0], published=studies.Published(
            STUDY.arms[0].published.source, (0.2, 0.3))), STUDY.arms[1]))
    run(tmp_path, ranged)
    root, md = studies.write_outputs(ranged, "pybullet", tmp_path)
    assert md.startswith("**A toy study** — published: a at 20–30 %.")
    assert "| 20–30 % |" in md and "| 90.0 % |" in md
    doc = json.loads((root / "table-pybullet.json").read_text())
    assert [r["published"] for r in doc["rows"]] == [[0.2, 0.3], 0.9]
    assert doc["published_finding"] == "a at 20–30 %"


def test_the_pairing_column_counts_what_the_records_share_seed_by_seed():
    """``pairing_check`` compares an arm's ``extra.pairing`` with the baseline's on each paired
    seed: a shared part, a part that differs on one seed, and records that predate it."""
    from resbench.studies.report import _pairing_text, pairing_check
    base = {0: {"train_resets": "r0", "residual_init": "i0", "critic_init": "c0", "prior": "p"},
            1: {"train_resets": "r1", "residual_init": "i1", "critic_init": "c1", "prior": "p"}}
    same = {s: dict(v) for s, v in base.items()}
    check = pairing_check(same, base, [0, 1])
    assert all(c == {"shared": 2, "differs": 0, "unrecorded": 0} for c in check.values())
    assert _pairing_text(check) == "same resets / actor init / critic init / prior"
    drifted = {0: dict(base[0]), 1: {**base[1], "residual_init": "other"}}
    check = pairing_check(drifted, base, [0, 1])
    assert check["residual_init"] == {"shared": 1, "differs": 1, "unrecorded": 0}
    assert _pairing_text(check) == "same resets / critic init / prior, actor init differs on 1"
    old = pairing_check({0: None, 1: None}, base, [0, 1])
    assert _pairing_text(old) == "not recorded"
    assert _pairing_text(pairing_check({0: dict(base[0]), 1: None}, base, [0, 1])) == (
        "resets unrecorded on 1, actor init unrecorded on 1, critic init unrecorded on 1, "
        "prior unrecorded on 1")
