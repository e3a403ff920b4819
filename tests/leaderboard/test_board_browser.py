"""The board in a real browser: headless Chromium (driven by playwright) loads ``index.html`` from
a local ``http.server`` and shows one linkable section per task × engine, verified rows ranked
above the others (which are listed apart), state and date on one line, a page that fits a 420 px
screen (tables scroll inside their own boxes), curves whose legend covers no line's end; it
sorts rows when a column header is clicked, shows a hostile method name as text, runs no other
script and asks for nothing outside the local server.

Needs playwright's Python client (``requirements-test``) and a Chromium binary: ``apt-get install
chromium`` (as root), or point ``RESBENCH_CHROMIUM`` at one; without them the tests are skipped.
``RESBENCH_BOARD_SCREENSHOT=PATH`` also saves the full-page screenshot there.
"""

from __future__ import annotations

import functools
import json
import os
import shutil
import struct
import threading
from dataclasses import dataclass, field
from http.server import SimpleHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import pytest

import leaderboard_helpers as lh
from resbench.cli import main
from resbench.leaderboard.verifications import VerificationEntry, write_verifications

sync_api = pytest.importorskip(
    "playwright.sync_api",
    reason="playwright's Python client is not installed: `pip install -r requirements-test.lock` "
           "(the tests use a system Chromium, no `playwright install` needed)")

HOSTILE = "<img src=x onerror=alert(1)>"
TASK = "block-insertion-v1"
OTHER_TASK = "peg-insertion-v1"
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
                 "--no-first-run", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync"]
INSTALL = ("install it with `apt-get install chromium` (as root) and rerun, or set "
           "RESBENCH_CHROMIUM to a Chromium binary")


def _chromium() -> str:
    """The Chromium binary: $RESBENCH_CHROMIUM, else ``chromium`` on PATH or /usr/bin/chromium;
    skips the test when there is none."""
    given = os.environ.get("RESBENCH_CHROMIUM")
    if given:
        if not (os.path.isfile(given) and os.access(given, os.X_OK)):
            pytest.fail(f"RESBENCH_CHROMIUM={given!r} is not an executable file; point it at a "
                        f"Chromium binary or unset it")
        return given
    found = shutil.which("chromium")
    if found is None and os.access("/usr/bin/chromium", os.X_OK):
        found = "/usr/bin/chromium"
    if found is None:
        pytest.skip(f"no Chromium binary found (PATH, /usr/bin/chromium): {INSTALL}")
    return found


# ---------------------------------------------------------------------------------------------
# The board: two tasks × two engines. block-insertion-v1 on pybullet (4 evaluation episodes per
# seed; claimed per-seed success rates → re-measured on 200 hidden episodes):
#   hostile.json  HOSTILE        residual-always   0.75 x4          → 0.75 x4         verified
#   gate.json     Distance gate  residual-d-gate   .5 .75 .25 1.0   → the same        verified
#   cheat.json    Inflated       residual-always   1.0 x3           → 0.1 x3          failed
#   promp.json    ProMP          promp (no policies) .25 .5 .5 .75  → —               none
# Verified rows ranked by score: gate (IQM 0.625) below hostile (0.75); cheat (claim 1.0, the
# highest) and promp follow apart, unranked. Each other section holds one verified learner and
# one promp row.
# ---------------------------------------------------------------------------------------------

SECTIONS = [(TASK, "pybullet"), (TASK, "sapien"), (OTHER_TASK, "pybullet"),
            (OTHER_TASK, "sapien")]
RANKED = ["hostile/hostile.json", "gate/gate.json"]
APART = ["cheat/cheat.json", "promp.json"]
"""Files by their path under the submissions folder (each with policies in its own folder)."""


def _learner(subs, tmp, name, method, outcomes, rates, ver, **kw):
    recs = lh.records(method, outcomes, **kw)
    path = lh.write_sub(subs, recs, name=name, method_name=kw.pop("label", name),
                        policies=lh.checkpoints(tmp / f"ck-{name}", recs))
    ver[name] = lh.verification(path, rates)


@pytest.fixture(scope="module")
def site(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("board")
    subs, ver = root / "subs", {}
    lh.write_sub(subs, lh.records("promp", [(1, 0, 0, 0), (1, 1, 0, 0), (0, 1, 1, 0),
                                            (1, 1, 1, 0)]), name="promp.json", method_name="ProMP",
                 links=["https://example.org/promp"])
    recs = lh.records("residual-always", [(1, 1, 1, 0)] * 4)
    path = lh.write_sub(subs / "hostile", recs, name="hostile.json", method_name=HOSTILE,
                        policies=lh.checkpoints(root / "ck-h", recs))
    ver["hostile/hostile.json"] = lh.verification(path, [0.75] * 4)
    recs = lh.records("residual-distance-gate", [(1, 1, 0, 0), (1, 1, 1, 0), (1, 0, 0, 0),
                                                 (1, 1, 1, 1)])
    path = lh.write_sub(subs / "gate", recs, name="gate.json", method_name="Distance gate",
                        policies=lh.checkpoints(root / "ck-g", recs))
    ver["gate/gate.json"] = lh.verification(path, [0.5, 0.75, 0.25, 1.0])
    recs = lh.records("residual-variance-gate", [(1, 1, 1, 1)] * 3)
    path = lh.write_sub(subs / "cheat", recs, name="cheat.json", method_name="Inflated claims",
                        policies=lh.checkpoints(root / "ck-c", recs))
    ver["cheat/cheat.json"] = lh.verification(path, [0.1] * 3)
    for task, engine in SECTIONS[1:]:
        tag = f"{task[:4]}-{engine}"
        recs = lh.records("residual-always", [(1, 1, 0, 0), (1, 1, 1, 0), (1, 1, 0, 0)],
                          task=task, backend=engine)
        path = lh.write_sub(subs / tag, recs, name="always.json",
                            method_name=f"Always ({engine})",
                            policies=lh.checkpoints(root / f"ck-{tag}", recs))
        ver[f"{tag}/always.json"] = lh.verification(path, [0.5, 0.75, 0.5])
        lh.write_sub(subs, lh.records("promp", [(1, 0, 0, 0)] * 3, task=task, backend=engine),
                     name=f"{tag}-promp.json", method_name="ProMP")
    vf = write_verifications(root / "verifications.json", ver)
    out = root / "site"
    assert main(["leaderboard", "build", str(subs), "--out", str(out),
                 "--verifications", str(vf)]) == 0
    return out


@pytest.fixture(scope="module")
def board(site) -> dict:
    b = json.loads((site / "board.json").read_text(encoding="utf-8"))
    rows = [r for r in b["rows"] if (r["task"], r["backend"]) == (TASK, "pybullet")]
    assert [r["file"] for r in rows] == RANKED + APART
    assert [r["verification"] for r in rows] == ["verified", "verified", "failed", "none"]
    assert b["skipped"] == [] and len(b["curves"]) == 4
    return b


class _QuietHandler(SimpleHTTPRequestHandler):
    def log_message(self, format, *args):   # noqa: A002 (the base class's name)
        pass


@pytest.fixture(scope="module")
def server(site):
    """``http://127.0.0.1:PORT/`` serving ``site`` from a thread."""
    httpd = ThreadingHTTPServer(("127.0.0.1", 0),
                                functools.partial(_QuietHandler, directory=str(site)))
    thread = threading.Thread(target=httpd.serve_forever, name="board-http", daemon=True)
    thread.start()
    try:
        yield f"http://127.0.0.1:{httpd.server_address[1]}/"
    finally:
        httpd.shutdown()
        httpd.server_close()
        thread.join(timeout=10)


@pytest.fixture(scope="module")
def browser(tmp_path_factory):
    """A headless Chromium context with a fresh profile folder."""
    exe = _chromium()
    with sync_api.sync_playwright() as pw:
        ctx = pw.chromium.launch_persistent_context(
            str(tmp_path_factory.mktemp("chromium-profile")), executable_path=exe,
            headless=True, args=CHROMIUM_ARGS, viewport={"width": 1280, "height": 900},
            service_workers="block")
        try:
            yield ctx
        finally:
            ctx.close()


@dataclass
class Visit:
    """A fresh page on the board and what happened while it was open."""

    page: sync_api.Page
    base: str
    outside: list[str] = field(default_factory=list)
    """URLs asked for that are not on the local server (blocked)."""
    local: list[str] = field(default_factory=list)
    """Paths asked for on the local server."""
    bad_responses: list[str] = field(default_factory=list)
    console_errors: list[str] = field(default_factory=list)
    dialogs: list[str] = field(default_factory=list)

    def assert_clean(self, curves: dict):
        """Nothing outside was asked for, every local request was index.html or a curve and
        got a 200, no console error (CSP violations are console errors), no dialog."""
        assert self.outside == []
        assert set(self.local) == {"/index.html"} | {"/" + c["src"] for c in curves.values()}
        assert self.bad_responses == []
        assert self.console_errors == []
        assert self.dialogs == []


@pytest.fixture
def visit(browser, server):
    page = browser.new_page()
    v = Visit(page, server)

    def route(r):
        if r.request.url.startswith(server):
            r.continue_()
        else:
            v.outside.append(r.request.url)
            r.abort("blockedbyclient")

    def on_dialog(d):
        v.dialogs.append(f"{d.type}: {d.message}")
        d.dismiss()

    page.route("**/*", route)
    page.on("request", lambda q: q.url.startswith(server)
            and v.local.append("/" + q.url[len(server):]))
    page.on("response", lambda r: r.status != 200 and v.bad_responses.append(f"{r.status} {r.url}"))
    page.on("console", lambda m: m.type == "error" and v.console_errors.append(m.text))
    page.on("pageerror", lambda e: v.console_errors.append(f"uncaught: {e}"))
    page.on("dialog", on_dialog)
    page.goto(server + "index.html", wait_until="load")
    try:
        yield v
    finally:
        page.close()


_ROWS_JS = """
(table) => Array.from(table.tBodies[0].rows).map((tr) => {
  const cell = (k) => tr.querySelector('td[data-key="' + k + '"]');
  const values = {};
  tr.querySelectorAll("td[data-key]").forEach((c) => { values[c.dataset.key] = c.dataset.value; });
  const method = cell("method"), state = cell("verified"), badge = state.querySelector(".badge");
  const mids = [], walk = document.createTreeWalker(state, NodeFilter.SHOW_TEXT);
  for (let n = walk.nextNode(); n; n = walk.nextNode()) {
    const range = document.createRange();
    range.selectNodeContents(n);
    Array.from(range.getClientRects()).forEach((r) => mids.push((r.top + r.bottom) / 2));
  }
  const lines = mids.filter((m, i) => mids.findIndex((o) => Math.abs(o - m) < 4) === i);
  return {file: tr.dataset.file, verification: tr.dataset.verification, values: values,
          rank: cell("rank").textContent,
          method: method.firstChild ? method.firstChild.textContent : "",
          method_elements: method.children.length, score: cell("score").textContent,
          claim: cell("claim").textContent, poi: cell("poi").textContent,
          state: state.textContent, state_lines: lines.length,
          badge_class: badge.className, badge_title: badge.title};
})
"""


def _table(page, task: str, engine: str = "pybullet", status: str = "verified"):
    return page.locator(f'table.board[data-task="{task}"][data-engine="{engine}"]'
                        f'[data-status="{status}"]')


def _rows(page, task: str, engine: str = "pybullet", status: str = "verified") -> list[dict]:
    return _table(page, task, engine, status).evaluate(_ROWS_JS)


def _f2(x: float | None) -> str:
    return "—" if x is None else f"{x:.2f}"


def _ci(x, ci) -> str:
    return "—" if x is None else f"{_f2(x)} [{_f2(ci[0])}, {_f2(ci[1])}]"


def test_one_linkable_section_per_task_and_engine(visit, board):
    page = visit.page
    got = page.locator("section.board-section").evaluate_all(
        "(ss) => ss.map((s) => [s.dataset.task, s.dataset.engine, s.id])")
    assert [g[:2] for g in got] == [list(k) for k in SECTIONS]
    assert [g[2] for g in got] == [f"{t}--{e}" for t, e in SECTIONS]
    links = page.locator("nav a").evaluate_all("(as) => as.map((a) => a.getAttribute('href'))")
    assert links == [f"#{t}--{e}" for t, e in SECTIONS]
    page.locator(f'nav a[href="#{OTHER_TASK}--sapien"]').click()
    assert page.evaluate("location.hash") == f"#{OTHER_TASK}--sapien"
    assert page.evaluate("document.querySelector(':target').id") == f"{OTHER_TASK}--sapien"
    top = page.locator(f'section[id="{OTHER_TASK}--sapien"]').evaluate(
        "(s) => s.getBoundingClientRect().top")
    assert 0 <= top < 900 and page.evaluate("window.scrollY") > 0   # scrolled to it
    visit.assert_clean(board["curves"])


def test_verified_rows_are_ranked_above_the_others(visit, board):
    page = visit.page
    for task, engine in SECTIONS:
        want = [r for r in board["rows"] if (r["task"], r["backend"]) == (task, engine)]
        ranked = _rows(page, task, engine, "verified")
        apart = _rows(page, task, engine, "unverified")
        assert [g["file"] for g in ranked + apart] == [r["file"] for r in want]
        assert {g["verification"] for g in ranked} == {"verified"}
        assert "verified" not in {g["verification"] for g in apart}
        assert [g["rank"] for g in apart] == ["—"] * len(apart)
        # the unverified table is below the verified one, in the same section
        below = page.evaluate(
            """([t, e]) => {
              const q = (st) => document.querySelector(
                'table.board[data-task="' + t + '"][data-engine="' + e + '"][data-status="' +
                st + '"]').getBoundingClientRect();
              return q("unverified").top - q("verified").bottom; }""", [task, engine])
        assert below > 0
        for g, r in zip(ranked + apart, want):
            assert g["method"] == r["method"] and g["method_elements"] == 0, g
            assert g["score"] == _ci(r["score"], r["score_ci"])
            assert g["claim"] == _ci(r["claim"], r["claim_ci"])
            assert g["poi"] == _f2(r["poi"])
            assert g["state_lines"] == 1, g                        # state and date: one line
            if r["checked"]:
                assert g["state"].endswith(r["checked"])
    got = {g["file"]: g for g in _rows(page, TASK) + _rows(page, TASK, status="unverified")}
    assert [got[f]["rank"] for f in RANKED] == ["1", "2"]
    assert [got[f]["score"][:4] for f in RANKED + APART] == ["0.75", "0.62", "0.10", "—"]
    assert got["cheat/cheat.json"]["claim"].startswith("1.00")     # the best claim, unranked
    assert got["cheat/cheat.json"]["badge_class"] == "badge failed"
    assert "disagree" in got["cheat/cheat.json"]["badge_title"]
    assert got["promp.json"]["badge_title"] == "no policies: claims only"
    visit.assert_clean(board["curves"])


def test_page_fits_a_420_px_screen(visit, board, tmp_path):
    page = visit.page
    page.set_viewport_size({"width": 420, "height": 900})
    page.wait_for_timeout(100)
    assert page.evaluate("document.documentElement.scrollWidth") <= 420
    wide = page.evaluate("""() => Array.from(document.querySelectorAll("body *"))
        .filter((el) => !el.closest(".scroll"))
        .map((el) => [el.tagName, el.className, el.getBoundingClientRect()])
        .filter(([t, c, r]) => r.width > 0 && (r.left < -0.5 || r.right > 420.5))
        .map(([t, c, r]) => t + "." + c + " " + r.left + ".." + r.right)""")
    assert wide == []
    boxes = page.locator(".scroll").evaluate_all(
        "(ds) => ds.map((d) => [d.getBoundingClientRect().left, d.getBoundingClientRect().right,"
        " d.scrollWidth > d.clientWidth, getComputedStyle(d).overflowX])")
    for left, right, overflows, overflow_x in boxes:
        assert left >= 8 and right <= 412 and overflow_x == "auto"    # margins on both sides
    assert any(o for _, _, o, _ in boxes)               # the tables do scroll in their boxes
    shot = tmp_path / "narrow.png"
    page.screenshot(path=str(shot), full_page=True)
    assert _png_size(shot)[0] == 420
    if os.environ.get("RESBENCH_BOARD_SCREENSHOT"):
        dest = Path(os.environ["RESBENCH_BOARD_SCREENSHOT"])
        dest.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(shot, dest.with_name(dest.stem + "_420px" + dest.suffix))
    visit.assert_clean(board["curves"])


# (column clicked, aria-sort it shows, block-insertion-v1 · pybullet's verified order after)
CLICKS = [
    ("method", "ascending", RANKED),                                 # "<" sorts before "D"
    ("method", "descending", RANKED[::-1]),
    ("score", "descending", RANKED),                                 # scores sort high first
    ("score", "ascending", RANKED[::-1]),
    ("rank", "ascending", RANKED),
]


def test_clicking_headers_sorts_rows(visit, board):
    page = visit.page
    other_before = [g["file"] for g in _rows(page, TASK, status="unverified")]
    for key, direction, order in CLICKS:
        _table(page, TASK).locator(f'th[data-key="{key}"] button').click()
        got = _rows(page, TASK)
        assert [g["file"] for g in got] == order, (key, direction)
        sorted_on = _table(page, TASK).locator("th[aria-sort]")
        assert sorted_on.count() == 1
        assert (sorted_on.get_attribute("data-key"), sorted_on.get_attribute("aria-sort")) \
            == (key, direction)
        vals = [g["values"][key] for g in got if g["values"][key] != ""]
        conv = str if key == "method" else float
        assert [conv(x) for x in vals] == sorted(map(conv, vals),
                                                 reverse=direction == "descending")
    assert [g["file"] for g in _rows(page, TASK, status="unverified")] == other_before
    visit.assert_clean(board["curves"])


def test_hostile_name_is_shown_as_text(visit, board):
    page = visit.page
    cell = page.locator('tr[data-file="hostile/hostile.json"] td[data-key="method"]')
    assert cell.inner_text() == HOSTILE
    assert cell.evaluate("(c) => c.children.length") == 0
    imgs = page.locator("img").evaluate_all("(is) => is.map((i) => i.getAttribute('src'))")
    assert sorted(imgs) == sorted(c["src"] for c in board["curves"].values())
    assert page.locator("[onerror], img[src='x']").count() == 0
    assert page.locator("script").count() == 1
    page.wait_for_timeout(200)             # a fired onerror would have shown its alert by now
    visit.assert_clean(board["curves"])     # no dialog, no request for /x, no console error


def _png_size(path: Path) -> tuple[int, int]:
    head = path.read_bytes()[:24]
    assert head[:8] == b"\x89PNG\r\n\x1a\n", path
    return struct.unpack(">II", head[16:24])


_LEGEND_JS = """(img) => {
  const r = img.getBoundingClientRect(), k = r.width / img.naturalWidth;
  const box = JSON.parse(img.dataset.legend).map((v) => v * k);
  const ends = JSON.parse(img.dataset.ends).map(([x, y]) => [x * k, y * k]);
  return {box: box, ends: ends, shown: [r.width, r.height],
          natural: [img.naturalWidth, img.naturalHeight], complete: img.complete};
}"""


def test_curves_load_with_a_legend_that_covers_no_line(visit, board, site, tmp_path):
    page = visit.page
    for sid, curve in board["curves"].items():
        img = page.locator(f'section[id="{sid}"] img.curves')
        assert img.get_attribute("src") == curve["src"]
        got = img.evaluate(_LEGEND_JS)
        assert got["complete"] and tuple(got["natural"]) == _png_size(site / curve["src"])
        assert got["shown"][0] <= 1280
        x0, y0, x1, y1 = got["box"]
        assert 0 <= x0 < x1 <= got["shown"][0] and 0 <= y0 < y1 <= got["shown"][1] + 0.5
        assert got["ends"], sid
        for x, y in got["ends"]:                       # every line's end, outside the legend
            assert not (x0 <= x <= x1 and y0 <= y <= y1), (sid, (x, y), got["box"])
            assert y < y0                              # the legend sits below the plot
    shot = tmp_path / "board.png"
    page.screenshot(path=str(shot), full_page=True)
    width, height = _png_size(shot)
    assert width >= 1280 and height > 900                       # the whole page, not the view
    if os.environ.get("RESBENCH_BOARD_SCREENSHOT"):
        dest = Path(os.environ["RESBENCH_BOARD_SCREENSHOT"])
        dest.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(shot, dest)
    visit.assert_clean(board["curves"])
