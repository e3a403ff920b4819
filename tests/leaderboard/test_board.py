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
                 description="desc <b>bold</b>", policies=checkpoint)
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
    assert r["promp.json"]["claim"] == 0.5 and r["promp.json"]["poi"] is None
    # learner: 0.75, 1.0, 0.75, 0.75 -> IQM 0.75; PoI vs promp: three 0.75 runs beat 3 of 4
    # promp runs and tie one (3.5 each), the 1.0 run beats all 4: (3 * 3.5 + 4) / 16 = 0.90625
    learner = r["alice/submission.json"]
    assert learner["claim"] == 0.75 and learner["poi"] == pytest.approx(0.90625)
    assert learner["baseline_file"] == "promp.json"
    # gate: 0.5 each seed vs promp: ties with 2, beats 1, loses 1 per run -> (1 + 1) / 4 = 0.5
    assert r["gate.json"]["poi"] == pytest.approx(0.5)
    # another task config: scored on other episodes than promp's, so no PoI
    assert r["loose.json"]["poi"] is None and r["loose.json"]["baseline_file"] is None
    for row in board["rows"]:
        assert row["claim_ci"][0] <= row["claim"] <= row["claim_ci"][1]
        assert row["score"] is None and row["rank"] is None            # nothing verified


def test_ci_is_the_documented_bootstrap(subs, tmp_path):
    out, board = build(subs, tmp_path, seed=3, reps=500)
    learner = rows_by_file(board)["alice/submission.json"]
    sha = hashlib.sha256((subs / "alice" / "submission.json").read_bytes()).hexdigest()
    rng = np.random.default_rng(stats.derive_seed(3, "board", sha))
    lo, hi = stats.stratified_bootstrap_ci([0.75, 1.0, 0.75, 0.75], stats.iqm, rng, reps=500)
    assert learner["claim_ci"] == [lo, hi]
    assert board["bootstrap"] == {"seed": 3, "reps": 500, "confidence": 0.95}


def test_ranking_and_ties(tmp_path):
    """Verified rows ranked by the re-measured score (ties share a rank); the others after
    them, unranked, failed first, whatever their claims."""
    root = tmp_path / "subs"
    made = {}
    for name, claims in [("a", [40, 40, 40]), ("b", [10, 10, 10]), ("c", [25, 25, 25]),
                         ("d", [50, 50, 50]), ("e", [45, 45, 45])]:
        recs = lh.records("residual-always", [[1] * k + [0] * (50 - k) for k in claims])
        made[name] = lh.write_sub(root, recs, name=f"{name}.json",
                                  policies=lh.checkpoints(tmp_path / f"ck-{name}", recs))
    ver = {"a.json": lh.verification(made["a"], [0.8] * 3),      # verified, score 0.8
           "b.json": lh.verification(made["b"], [0.2] * 3),      # verified, score 0.2
           "c.json": lh.verification(made["c"], [0.5] * 3),      # verified, score 0.5
           "d.json": lh.verification(made["d"], [0.1] * 3)}      # claims 1.0: failed
    assert [ver[k].verified for k in sorted(ver)] == [True, True, True, False]
    vf = write_verifications(tmp_path / "ver.json", ver)
    _, board = build(root, tmp_path, verifications=vf)
    got = [(r["file"], r["rank"], r["verification"]) for r in board["rows"]]
    assert got == [("a.json", 1, "verified"), ("c.json", 2, "verified"), ("b.json", 3, "verified"),
                   ("d.json", None, "failed"), ("e.json", None, "none")]
    r = rows_by_file(board)
    assert r["a.json"]["score"] == pytest.approx(0.8) and r["d.json"]["score"] == pytest.approx(0.1)
    assert r["d.json"]["claim"] == 1.0                           # the highest claim: not ranked


def test_skipped_files_are_listed_and_artifacts_are_not(subs, tmp_path):
    _, board = build(subs, tmp_path)
    skipped = {s["file"]: s["reason"] for s in board["skipped"]}
    assert set(skipped) == {"broken.json", "nan.json"}
    assert "NaN" in skipped["nan.json"] and "invalid JSON" in skipped["broken.json"]


def test_verification_entries(subs, tmp_path):
    alice = subs / "alice" / "submission.json"
    good = lh.verification(alice, [0.75, 1.0, 0.75, 0.75])
    vf = write_verifications(tmp_path / "ver.json", {
        "alice/submission.json": good,
        "gone.json": good,                                     # no such file on the board
        # an entry of another file (edited after verification) vouches for nothing
        "gate.json": good.model_copy(update={"submission_sha256": "0" * 64})})
    _, board = build(subs, tmp_path, verifications=vf)
    r = rows_by_file(board)
    assert r["alice/submission.json"]["verification"] == "verified"
    assert r["alice/submission.json"]["rank"] == 1
    assert r["alice/submission.json"]["score"] == pytest.approx(0.75)
    assert r["alice/submission.json"]["hidden_episodes"] == 200
    assert r["gate.json"]["verification"] == "none" and r["gate.json"]["score"] is None
    assert board["verifications_unmatched"] == ["gone.json"]
    assert load_verifications(vf)["gone.json"].seeds[1].hidden_successes == 200


def test_an_entry_must_hold_the_file_s_own_claims(subs, tmp_path):
    alice = subs / "alice" / "submission.json"
    entry = lh.verification(alice, [0.75, 1.0, 0.75, 0.75]).model_dump(mode="json")
    entry["seeds"][0]["claimed_successes"] = 2            # the file claims 3 of 4
    vf = write_verifications(tmp_path / "ver.json", {
        "alice/submission.json": VerificationEntry.model_validate(entry)})
    _, board = build(subs, tmp_path, verifications=vf)
    assert rows_by_file(board)["alice/submission.json"]["verification"] == "none"


_SEED = ('{"seed": 0, "claimed_successes": 3, "public_episodes": 4, "hidden_successes": %s, '
         '"hidden_episodes": 200, "p_value": 1.0, "rejected": false, "replay_mismatches": 0}')
_ENTRY = ('{"a.json": {"verified": %s, "test": "t", "alpha": 0.05, "seeds": [%s], '
          '"pooled_p": 1.0, "submission_sha256": "' + "0" * 64 + '", '
          '"checked": "2026-01-01T00:00:00Z"%s}}')


@pytest.mark.parametrize("text, words", [
    (_ENTRY % ("true", _SEED % 10, ""), "what the test decides"),
    (_ENTRY % ("true", _SEED % 500, ""), "successes cannot exceed episodes"),
    (_ENTRY % ('"yes"', _SEED % 150, ""), '["a.json"].verified'),
    (_ENTRY % ("true", _SEED % 150, ', "extra": 1'), "extra"),
    (_ENTRY % ("true", _SEED % 150 + ", " + _SEED % 150, ""), "each seed once"),
    ('{"../a.json": ' + _ENTRY.split(": ", 1)[1] % ("true", _SEED % 150, ""),
     "not a path relative"),
    (_ENTRY % ("true", _SEED % "NaN", ""), "NaN"),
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
        assert cells["method"] == r["method"]
        assert cells["rank"] == ("" if r["rank"] is None else str(r["rank"]))
        assert float(cells["claim"]) == r["claim"]
        assert cells["poi"] == ("" if r["poi"] is None else repr(r["poi"]))
        assert cells["verified"] == r["verification"]
    assert EVIL not in page and "&lt;script&gt;alert(1)&lt;/script&gt;" in page
    assert "<b>bold</b>" not in page
    assert t.scripts == 1                                     # only the page's own
    assert re.search(r'<th data-key="score"[^>]*><button', page)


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
    assert img == ["curves/block-insertion-v1--pybullet.png"]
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
