"""The static board: scores written out by hand, PoI against the right baseline, verification
entries, escaping, a self-contained page, and a build that writes only its output folder."""

from __future__ import annotations

import base64
import hashlib
import json
import re
from html.parser import HTMLParser

import numpy as np
import pytest

import leaderboard_helpers as lh
from resbench.leaderboard import board as board_mod
from resbench.leaderboard.board import BoardError, build_board
from resbench.leaderboard.verifications import (VerificationEntry, VerificationError,
                                                load_verifications, write_verifications)
from resbench.results import stats

EVIL = "<script>alert(1)</script>"


@pytest.fixture
def subs(tmp_path, promp_records, learner_records, checkpoint):
    """A submissions folder: promp (IQM 0.5), a learner with artifact (IQM 0.75), a second
    learner (IQM 0.5), a learner on another task config, and two invalid files."""
    root = tmp_path / "subs"
    lh.write_sub(root, promp_records, name="promp.json", method_name="ProMP",
                 links=["https://example.org/promp"])
    lh.write_sub(root / "alice", learner_records, name="submission.json", method_name=EVIL,
                 description="desc <b>bold</b>", artifact=checkpoint)
    lh.write_sub(root, lh.records("residual-distance-gate", [(1, 0, 1, 0)] * 4), name="gate.json",
                 method_name="Gate")
    lh.write_sub(root, lh.records("residual-always", [(1, 1, 1, 1)] * 3,
                                  task_config={"clearance": 0.003}), name="loose.json",
                 method_name="Loose")
    (root / "broken.json").write_text('{"schema_version": ')
    (root / "nan.json").write_text('{"a": NaN}')
    (root / ".hidden").mkdir()
    (root / ".hidden" / "x.json").write_text("garbage")
    return root


def rows_by_file(board: dict) -> dict:
    return {r["file"]: r for r in board["rows"]}


def build(subs, tmp_path, **kw):
    kw.setdefault("reps", 200)                  # the default 2000 only costs time here
    out = build_board(subs, tmp_path / "site", **kw)
    return out, json.loads((out / "board.json").read_text())


def test_scores_written_out(subs, tmp_path):
    out, board = build(subs, tmp_path)
    r = rows_by_file(board)
    # promp: per-seed 0.25, 0.5, 0.5, 0.75 -> IQM = mean of the middle two = 0.5
    assert r["promp.json"]["iqm"] == 0.5 and r["promp.json"]["poi"] is None
    # learner: 0.75, 1.0, 0.75, 0.75 -> IQM 0.75; PoI vs promp: three 0.75 runs beat 3 of 4
    # promp runs and tie one (3.5 each), the 1.0 run beats all 4: (3 * 3.5 + 4) / 16 = 0.90625
    learner = r["alice/submission.json"]
    assert learner["iqm"] == 0.75 and learner["poi"] == pytest.approx(0.90625)
    assert learner["baseline_file"] == "promp.json"
    # gate: 0.5 each seed vs promp: ties with 2, beats 1, loses 1 per run -> (1 + 1) / 4 = 0.5
    assert r["gate.json"]["poi"] == pytest.approx(0.5)
    # another task config: scored on other episodes than promp's, so no PoI
    assert r["loose.json"]["poi"] is None and r["loose.json"]["baseline_file"] is None
    for row in board["rows"]:
        assert row["ci_low"] <= row["iqm"] <= row["ci_high"]


def test_ci_is_the_documented_bootstrap(subs, tmp_path):
    out, board = build(subs, tmp_path, seed=3, reps=500)
    learner = rows_by_file(board)["alice/submission.json"]
    sha = hashlib.sha256((subs / "alice" / "submission.json").read_bytes()).hexdigest()
    rng = np.random.default_rng(stats.derive_seed(3, "board", sha))
    lo, hi = stats.stratified_bootstrap_ci([0.75, 1.0, 0.75, 0.75], stats.iqm, rng, reps=500)
    assert (learner["ci_low"], learner["ci_high"]) == (lo, hi)
    assert board["bootstrap"] == {"seed": 3, "reps": 500, "confidence": 0.95}


def test_ranking_and_ties(subs, tmp_path):
    _, board = build(subs, tmp_path)
    task = [r for r in board["rows"] if r["task"] == "block-insertion-v1"]
    assert [(r["rank"], r["file"]) for r in task][:1] == [(1, "loose.json")]     # IQM 1.0
    ranks = {r["file"]: r["rank"] for r in task}
    assert ranks["alice/submission.json"] == 2
    assert ranks["promp.json"] == ranks["gate.json"] == 3                           # both 0.5
    assert [r["iqm"] for r in task] == sorted((r["iqm"] for r in task), reverse=True)


def test_skipped_files_are_listed_and_artifacts_are_not(subs, tmp_path):
    _, board = build(subs, tmp_path)
    skipped = {s["file"]: s["reason"] for s in board["skipped"]}
    assert set(skipped) == {"broken.json", "nan.json"}
    assert "NaN" in skipped["nan.json"] and "invalid JSON" in skipped["broken.json"]


def test_verification_entries(subs, tmp_path):
    sha = hashlib.sha256((subs / "alice" / "submission.json").read_bytes()).hexdigest()
    vf = write_verifications(tmp_path / "ver.json", {
        "alice/submission.json": VerificationEntry(verified=True, claimed=0.75,
                                                   remeasured_ci=(0.6, 0.9),
                                                   submission_sha256=sha),
        "gate.json": VerificationEntry(verified=True, claimed=0.7, remeasured_ci=(0.6, 0.9)),
        "promp.json": VerificationEntry(verified=True, claimed=0.5, remeasured_ci=(0.4, 0.6),
                                        submission_sha256="0" * 64),
        "gone.json": VerificationEntry(verified=False, claimed=0.1, detail="no artifact"),
        # the policy of seed 1 re-measured: its claim is that seed's rate (1.0), not the IQM
        "loose.json": VerificationEntry(verified=True, claimed=1.0, seed=1,
                                        remeasured_ci=(0.9, 1.0), hidden_episodes=100_000),
        "many.json": VerificationEntry(verified=True, claimed=0.5, seed=1,
                                       remeasured_ci=(0.4, 0.6)),
    })
    assert load_verifications(vf)["gone.json"].remeasured_ci is None
    _, board = build(subs, tmp_path, verifications=vf)
    r = rows_by_file(board)
    assert r["alice/submission.json"]["verified"] is True
    assert r["alice/submission.json"]["remeasured_ci"] == [0.6, 0.9]
    assert r["gate.json"]["verified"] is False       # claims another score than the file's
    assert r["promp.json"]["verified"] is False      # verified another file
    assert r["loose.json"]["verified"] is True       # seed 1's claimed rate
    assert r["gate.json"]["remeasured_ci"] == [0.6, 0.9]
    assert board["verifications_unmatched"] == ["gone.json", "many.json"]


def test_a_seed_entry_must_claim_that_seed_s_rate(subs, tmp_path):
    vf = write_verifications(tmp_path / "ver.json", {
        "promp.json": VerificationEntry(verified=True, claimed=0.5, seed=0,   # seed 0 has 0.25
                                        remeasured_ci=(0.4, 0.6)),
        "gate.json": VerificationEntry(verified=True, claimed=0.5, seed=9,    # no seed 9
                                       remeasured_ci=(0.4, 0.6))})
    _, board = build(subs, tmp_path, verifications=vf)
    r = rows_by_file(board)
    assert r["promp.json"]["verified"] is False and r["gate.json"]["verified"] is False


@pytest.mark.parametrize("text, words", [
    ('{"a.json": {"verified": true, "claimed": 0.9, "remeasured_ci": [0.1, 0.2]}}',
     "only when claimed lies in"),
    ('{"a.json": {"verified": false, "claimed": 0.5, "remeasured_ci": [0.3, 0.2]}}', "lo <= hi"),
    ('{"a.json": {"verified": "yes", "claimed": 0.5}}', '["a.json"].verified'),
    ('{"a.json": {"verified": false, "claimed": 0.5, "extra": 1}}', "extra"),
    ('{"../a.json": {"verified": false, "claimed": 0.5}}', "not a path relative"),
    ('{"a.json": {"verified": false, "claimed": NaN}}', "NaN"),
    ("[1]", "valid dictionary"),
])
def test_bad_verification_files_are_refused(subs, tmp_path, text, words):
    vf = tmp_path / "v.json"
    vf.write_text(text)
    with pytest.raises(VerificationError, match=re.escape(words)):
        build_board(subs, tmp_path / "site", verifications=vf, reps=10)
    assert not (tmp_path / "site").exists()


class _Table(HTMLParser):
    """Rows of the page: file -> {key: data-value}; plus every tag's attributes."""

    def __init__(self):
        super().__init__()
        self.rows: dict[str, dict] = {}
        self.tags: list[tuple[str, dict]] = []
        self.scripts = 0
        self._row = None

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        self.tags.append((tag, a))
        self.scripts += tag == "script"
        if tag == "tr" and "data-file" in a:
            self._row = self.rows.setdefault(a["data-file"], {})
        elif tag == "td" and self._row is not None:
            self._row[a["data-key"]] = a["data-value"]


def test_page_matches_board_json_and_escapes(subs, tmp_path):
    out, board = build(subs, tmp_path)
    page = (out / "index.html").read_text()
    t = _Table()
    t.feed(page)
    assert set(t.rows) == {r["file"] for r in board["rows"]}
    for r in board["rows"]:
        cells = t.rows[r["file"]]
        assert cells["method"] == r["method"] and int(cells["rank"]) == r["rank"]
        assert float(cells["iqm"]) == r["iqm"]
        assert cells["poi"] == ("" if r["poi"] is None else repr(r["poi"]))
        assert cells["verified"] == str(int(r["verified"]))
    assert EVIL not in page and "&lt;script&gt;alert(1)&lt;/script&gt;" in page
    assert "<b>bold</b>" not in page
    assert t.scripts == 1                                     # only the page's own
    assert re.search(r'<th data-key="iqm"[^>]*><button', page)


def test_page_is_self_contained(subs, tmp_path):
    out, board = build(subs, tmp_path)
    page = (out / "index.html").read_text()
    t = _Table()
    t.feed(page)
    for tag, a in t.tags:
        for attr in ("src", "href"):
            if attr in a and not (tag == "a" and a[attr] in sum((r["links"] for r in
                                                                  board["rows"]), [])):
                assert not re.match(r"^[a-z]+:", a[attr]) or a[attr] == "data:,", (tag, a)
    img = [a["src"] for tag, a in t.tags if tag == "img"]
    assert img == ["curves/block-insertion-v1.png"]
    assert (out / img[0]).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # The CSP allows exactly the inline script that is on the page.
    script = page.split("<script>")[1].split("</script>")[0]
    digest = base64.b64encode(hashlib.sha256(script.encode()).digest()).decode()
    csp = [a["content"] for tag, a in t.tags if a.get("http-equiv") == "Content-Security-Policy"]
    assert f"script-src 'sha256-{digest}'" in csp[0] and "default-src 'none'" in csp[0]


def test_build_writes_only_its_output_folder(subs, tmp_path):
    before_subs = lh.listing(subs)
    before_top = sorted(p.name for p in tmp_path.iterdir())
    build(subs, tmp_path)
    build(subs, tmp_path)                                     # replaces its own board
    assert lh.listing(subs) == before_subs
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(before_top + ["site"])


def test_failed_build_leaves_nothing(subs, tmp_path, monkeypatch):
    build(subs, tmp_path)
    old = lh.listing(tmp_path / "site")

    def boom(board):
        raise RuntimeError("render failed")
    import resbench.leaderboard.render as render
    monkeypatch.setattr(render, "render_html", boom)
    with pytest.raises(RuntimeError):
        build(subs, tmp_path)
    assert lh.listing(tmp_path / "site") == old
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


def test_output_folder_checks(subs, tmp_path):
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "thesis.tex").write_text("precious")
    with pytest.raises(BoardError, match="holds no board"):
        build_board(subs, tmp_path / "mine", reps=10)
    assert (tmp_path / "mine" / "thesis.tex").read_text() == "precious"
    with pytest.raises(BoardError, match="submissions folder"):
        build_board(subs / "alice", subs, reps=10)
    with pytest.raises(BoardError, match="no submissions folder"):
        build_board(tmp_path / "nope", tmp_path / "site")
    # An output folder inside the submissions folder is not read as submissions.
    build_board(subs, subs / "site", reps=10)
    board = json.loads(build_board(subs, subs / "site", reps=10).joinpath("board.json")
                       .read_text())
    assert not [s for s in board["skipped"] if s["file"].startswith("site/")]


def test_empty_folder_gives_an_empty_board(tmp_path):
    (tmp_path / "subs").mkdir()
    out = build_board(tmp_path / "subs", tmp_path / "site", reps=10)
    assert json.loads((out / "board.json").read_text())["rows"] == []
    assert "No valid submissions yet" in (out / "index.html").read_text()


def test_baseline_choice_prefers_most_seeds(tmp_path, promp_records):
    root = tmp_path / "subs"
    lh.write_sub(root, promp_records[:3], name="few.json")
    lh.write_sub(root, promp_records, name="many.json")
    lh.write_sub(root, lh.records("residual-always", [(1, 1, 1, 1)] * 3), name="l.json")
    rows = rows_by_file(json.loads(
        build_board(root, tmp_path / "site", reps=10).joinpath("board.json").read_text()))
    assert rows["l.json"]["baseline_file"] == "many.json"
    assert rows["few.json"]["baseline_file"] == "many.json"
    assert rows["many.json"]["poi"] is None
    assert board_mod.BASELINE == "promp"
