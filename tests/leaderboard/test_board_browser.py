"""The board in a real browser: headless Chromium (driven by playwright) loads ``index.html`` from
a local ``http.server`` and shows the rows of ``board.json``, sorts them when a column header is
clicked, shows a hostile method name as text, runs no other script, loads its curve images and
asks for nothing outside the local server.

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
# The board: six submissions on two tasks and two engines.
#
# block-insertion-v1 (4 evaluation episodes per seed; per-seed success rates):
#   promp.json  ProMP               pybullet  0.25 0.5 0.5 0.75  IQM 0.5    PoI -      verified
#   hostile.json  HOSTILE           pybullet  0.75 x4            IQM 0.75   PoI 0.875  verified
#   gate.json   Distance gate       pybullet  0.5 0.75 0.25 1.0  IQM 0.625  PoI 0.625
#   ms.json     Always (ManiSkill)  maniskill 1.0 x3             IQM 1.0    PoI - (no promp there)
# PoI of hostile: each 0.75 beats 3 promp runs and ties 1: 3.5 / 4 = 0.875. PoI of gate:
# 0.5 -> (1 + 2/2) / 4, 0.75 -> 3.5 / 4, 0.25 -> 0.5 / 4, 1.0 -> 4 / 4; mean 0.625.
# peg-insertion-v1: peg_promp.json ProMP (IQM 0.25), peg_gate.json Gate (IQM 0.5).
# ---------------------------------------------------------------------------------------------

RANKED = ["ms.json", "hostile.json", "gate.json", "promp.json"]
"""block-insertion-v1's rows by rank (IQM 1.0, 0.75, 0.625, 0.5)."""


@pytest.fixture(scope="module")
def site(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("board")
    subs = root / "subs"
    lh.write_sub(subs, lh.records("promp", [(1, 0, 0, 0), (1, 1, 0, 0), (0, 1, 1, 0),
                                            (1, 1, 1, 0)]), name="promp.json", method_name="ProMP",
                 links=["https://example.org/promp"])
    lh.write_sub(subs, lh.records("residual-always", [(1, 1, 1, 0)] * 4), name="hostile.json",
                 method_name=HOSTILE)
    lh.write_sub(subs, lh.records("residual-distance-gate", [(1, 1, 0, 0), (1, 1, 1, 0),
                                                             (1, 0, 0, 0), (1, 1, 1, 1)]),
                 name="gate.json", method_name="Distance gate")
    lh.write_sub(subs, lh.records("residual-always", [(1, 1, 1, 1)] * 3, backend="maniskill"),
                 name="ms.json", method_name="Always (ManiSkill)")
    lh.write_sub(subs, lh.records("promp", [(1, 0, 0, 0)] * 3, task=OTHER_TASK),
                 name="peg_promp.json", method_name="ProMP")
    lh.write_sub(subs, lh.records("residual-distance-gate", [(1, 1, 0, 0)] * 3, task=OTHER_TASK),
                 name="peg_gate.json", method_name="Gate")
    ver = write_verifications(root / "verifications.json", {
        "promp.json": VerificationEntry(verified=True, claimed=0.5, remeasured_ci=(0.4, 0.6)),
        "hostile.json": VerificationEntry(verified=True, claimed=0.75,
                                          remeasured_ci=(0.6, 0.9))})
    out = root / "site"
    assert main(["leaderboard", "build", str(subs), "--out", str(out),
                 "--verifications", str(ver)]) == 0
    return out


@pytest.fixture(scope="module")
def board(site) -> dict:
    b = json.loads((site / "board.json").read_text(encoding="utf-8"))
    assert [r["file"] for r in b["rows"] if r["task"] == TASK] == RANKED
    assert {r["file"] for r in b["rows"] if r["verified"]} == {"promp.json", "hostile.json"}
    assert b["skipped"] == [] and set(b["curves"]) == {TASK, OTHER_TASK}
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
        assert set(self.local) == {"/index.html"} | {"/" + p for p in curves.values()}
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
  const method = cell("method"), badge = cell("verified").querySelector(".badge");
  return {file: tr.dataset.file, values: values, rank: cell("rank").textContent,
          method: method.firstChild ? method.firstChild.textContent : "",
          method_elements: method.children.length, iqm: cell("iqm").textContent,
          poi: cell("poi").textContent, engine: cell("engine").textContent,
          badge: badge.textContent, badge_class: badge.className, badge_title: badge.title};
})
"""


def _table(page, task: str):
    return page.locator(f'table.board[data-task="{task}"]')


def _rows(page, task: str) -> list[dict]:
    return _table(page, task).evaluate(_ROWS_JS)


def _f2(x: float | None) -> str:
    return "—" if x is None else f"{x:.2f}"


def test_rows_match_board_json(visit, board):
    page = visit.page
    tasks = page.locator("table.board").evaluate_all("(ts) => ts.map((t) => t.dataset.task)")
    assert tasks == [TASK, OTHER_TASK]
    for task in tasks:
        want = [r for r in board["rows"] if r["task"] == task]
        got = _rows(page, task)
        assert [g["file"] for g in got] == [r["file"] for r in want]     # in rank order
        for g, r in zip(got, want):
            assert g["method"] == r["method"] and g["method_elements"] == 0, g
            assert int(g["rank"]) == int(g["values"]["rank"]) == r["rank"]
            assert float(g["values"]["iqm"]) == r["iqm"]
            assert g["iqm"] == f'{_f2(r["iqm"])} [{_f2(r["ci_low"])}, {_f2(r["ci_high"])}]'
            assert g["poi"] == _f2(r["poi"])
            assert g["engine"] == f'{r["backend"]} {r["backend_version"]}'
            if r["verified"]:
                lo, hi = r["remeasured_ci"]
                assert (g["badge"], g["badge_class"]) == ("verified", "badge verified")
                assert f"[{_f2(lo)}, {_f2(hi)}]" in g["badge_title"]
            else:
                assert (g["badge"], g["badge_class"]) == ("unverified", "badge unverified")
    # The numbers written out above, as the page shows them.
    got = {g["file"]: g for g in _rows(page, TASK)}
    assert [got[f]["iqm"][:4] for f in RANKED] == ["1.00", "0.75", "0.62", "0.50"]
    assert [got[f]["poi"] for f in RANKED] == ["—", "0.88", "0.62", "—"]
    assert got["ms.json"]["engine"].startswith("maniskill ")
    assert page.locator(".badge.verified").count() == 2
    assert page.locator(f'table[data-task="{TASK}"] th[aria-sort]').evaluate_all(
        "(hs) => hs.map((h) => [h.dataset.key, h.getAttribute('aria-sort')])"
    ) == [["rank", "ascending"]]
    visit.assert_clean(board["curves"])


# (column clicked, aria-sort it shows, block-insertion-v1's order after the click)
CLICKS = [
    ("method", "ascending", ["hostile.json", "ms.json", "gate.json", "promp.json"]),  # "<" < "A"
    ("method", "descending", ["promp.json", "gate.json", "ms.json", "hostile.json"]),
    ("iqm", "descending", RANKED),                                 # scores sort high first
    ("iqm", "ascending", ["promp.json", "gate.json", "hostile.json", "ms.json"]),
    # rows without a PoI go last in either direction, in the order they had
    ("poi", "descending", ["hostile.json", "gate.json", "promp.json", "ms.json"]),
    ("poi", "ascending", ["gate.json", "hostile.json", "promp.json", "ms.json"]),
    ("rank", "ascending", RANKED),
]


def test_clicking_headers_sorts_rows(visit, board):
    page = visit.page
    other_before = [g["file"] for g in _rows(page, OTHER_TASK)]
    for key, direction, order in CLICKS:
        _table(page, TASK).locator(f'th[data-key="{key}"] button').click()
        got = _rows(page, TASK)
        assert [g["file"] for g in got] == order, (key, direction)
        sorted_on = _table(page, TASK).locator("th[aria-sort]")
        assert sorted_on.count() == 1
        assert (sorted_on.get_attribute("data-key"), sorted_on.get_attribute("aria-sort")) \
            == (key, direction)
        # the DOM order is sorted on the clicked column (values present first)
        vals = [g["values"][key] for g in got if g["values"][key] != ""]
        conv = str if key == "method" else float
        assert [conv(x) for x in vals] == sorted(map(conv, vals),
                                                 reverse=direction == "descending")
    assert [g["file"] for g in _rows(page, OTHER_TASK)] == other_before   # its own table only
    visit.assert_clean(board["curves"])


def test_hostile_name_is_shown_as_text(visit, board):
    page = visit.page
    cell = page.locator('tr[data-file="hostile.json"] td[data-key="method"]')
    assert cell.inner_text() == HOSTILE
    assert cell.evaluate("(c) => c.children.length") == 0
    # the only images are the curves; no element carries an inline handler; one script
    imgs = page.locator("img").evaluate_all("(is) => is.map((i) => i.getAttribute('src'))")
    assert sorted(imgs) == sorted(board["curves"].values())
    assert page.locator("[onerror], img[src='x']").count() == 0
    assert page.locator("script").count() == 1
    page.wait_for_timeout(200)             # a fired onerror would have shown its alert by now
    visit.assert_clean(board["curves"])     # no dialog, no request for /x, no console error


def _png_size(path: Path) -> tuple[int, int]:
    head = path.read_bytes()[:24]
    assert head[:8] == b"\x89PNG\r\n\x1a\n", path
    return struct.unpack(">II", head[16:24])


def test_curves_load_and_screenshot(visit, board, site, tmp_path):
    page = visit.page
    for task, rel in board["curves"].items():
        img = page.locator(f'section[data-task="{task}"] img.curves')
        assert img.get_attribute("src") == rel
        shown = img.evaluate("(i) => [i.complete, i.naturalWidth, i.naturalHeight]")
        assert shown[0] and shown[1] > 0 and tuple(shown[1:]) == _png_size(site / rel)
    shot = tmp_path / "board.png"
    page.screenshot(path=str(shot), full_page=True)
    width, height = _png_size(shot)
    assert width >= 1280 and height > 900                       # the whole page, not the view
    if os.environ.get("RESBENCH_BOARD_SCREENSHOT"):
        dest = Path(os.environ["RESBENCH_BOARD_SCREENSHOT"])
        dest.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(shot, dest)
    visit.assert_clean(board["curves"])
