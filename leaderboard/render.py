"""The board's page and curve images, drawn from the ``board.json`` data only.

``render_html(board)`` returns ``index.html``: one table per task (rank, method, IQM [95 % CI],
P(> promp), engine, verified badge, date, links), sortable by clicking a column header, with the
task's curve image below. Everything taken from a submission is escaped (``html.escape``); links
are http(s) URLs (the schema refuses others). The page needs nothing else: no external asset, no
server (it works from ``file://`` and from ``python -m http.server``); its inline script and style
are the only ones allowed to run, by a Content-Security-Policy naming their SHA-256.

Table markup the browser test relies on: ``<table class="board" data-task=TASK>``; each body row
``<tr data-file=FILE>`` with one ``<td data-key=KEY data-value=VALUE>`` per column, KEY one of
``COLUMNS``, VALUE the number or text sorted on (empty when there is none); each header
``<th data-key=KEY aria-sort=...>`` holds a ``<button>``.

``write_curves`` draws ``curves/<task>.png`` with matplotlib's Agg canvas (no display, no global
pyplot state): per submission the IQM across seeds of the success rate at each curve point; a
fixed method is a dashed horizontal line at its score.
"""

from __future__ import annotations

import base64
import hashlib
import html
import re
from pathlib import Path

from resbench.leaderboard.schema import Submission
from resbench.results import stats

COLUMNS = ("rank", "method", "iqm", "poi", "engine", "verified", "date", "links")
_HEADERS = {"rank": "Rank", "method": "Method", "iqm": "IQM [95% CI]", "poi": "P(&gt; promp)",
            "engine": "Engine", "verified": "Verified", "date": "Date", "links": "Links"}
_NUMERIC = {"rank", "iqm", "poi", "verified"}
_FIRST_DESC = {"iqm", "poi", "verified", "date"}
"""Columns whose first click sorts high to low."""
MAX_LEGEND = 20

_STYLE = """
body { font-family: system-ui, sans-serif; margin: 2em auto; max-width: 72em; color: #222; }
table.board { border-collapse: collapse; width: 100%; margin-bottom: 1em; }
th, td { border-bottom: 1px solid #ddd; padding: 0.35em 0.6em; text-align: left;
         vertical-align: top; }
th button { font: inherit; font-weight: bold; background: none; border: none; cursor: pointer;
            padding: 0; }
th[aria-sort="ascending"] button::after { content: " \\25B2"; }
th[aria-sort="descending"] button::after { content: " \\25BC"; }
td.num { font-variant-numeric: tabular-nums; white-space: nowrap; }
.desc { color: #666; font-size: 0.85em; }
.badge { border-radius: 0.8em; padding: 0.1em 0.6em; font-size: 0.85em; white-space: nowrap; }
.badge.verified { background: #d4f4dd; color: #135e2b; }
.badge.unverified { background: #eee; color: #666; }
img.curves { max-width: 100%; }
"""

_SCRIPT = """
(function () {
  "use strict";
  function value(row, key) {
    var c = row.querySelector('td[data-key="' + key + '"]');
    return c ? c.getAttribute("data-value") : "";
  }
  function sortTable(table, th) {
    var key = th.getAttribute("data-key");
    var numeric = th.getAttribute("data-type") === "number";
    var current = th.getAttribute("aria-sort");
    var dir = current ? (current === "ascending" ? "descending" : "ascending")
                      : (th.getAttribute("data-first") || "ascending");
    var body = table.tBodies[0];
    var rows = Array.prototype.slice.call(body.rows);
    var keyed = rows.map(function (r, i) { return { row: r, v: value(r, key), i: i }; });
    keyed.sort(function (a, b) {
      var c;
      if (numeric) {
        var x = a.v === "" ? NaN : parseFloat(a.v), y = b.v === "" ? NaN : parseFloat(b.v);
        if (isNaN(x) || isNaN(y)) {
          if (isNaN(x) && isNaN(y)) { return a.i - b.i; }
          return isNaN(x) ? 1 : -1;  /* rows without a value last, in either direction */
        }
        c = x - y;
      } else {
        c = a.v < b.v ? -1 : (a.v > b.v ? 1 : 0);
      }
      if (dir === "descending") { c = -c; }
      return c || a.i - b.i;
    });
    keyed.forEach(function (k) { body.appendChild(k.row); });
    Array.prototype.forEach.call(table.tHead.rows[0].cells, function (h) {
      h.removeAttribute("aria-sort");
    });
    th.setAttribute("aria-sort", dir);
  }
  Array.prototype.forEach.call(document.querySelectorAll("table.board"), function (table) {
    Array.prototype.forEach.call(table.tHead.rows[0].cells, function (th) {
      var button = th.querySelector("button");
      if (button) {
        button.addEventListener("click", function () { sortTable(table, th); });
      }
    });
  });
})();
"""


def _csp_hash(text: str) -> str:
    return "'sha256-" + base64.b64encode(hashlib.sha256(text.encode()).digest()).decode() + "'"


def _e(x: object) -> str:
    return html.escape(str(x), quote=True)


def task_slug(task: str) -> str:
    """File-name-safe form of a task id (ids are ``[a-z0-9-]`` already)."""
    return re.sub(r"[^a-z0-9-]", "-", task.lower())[:80] or "task"


def _fmt(x: float | None, digits: int = 2) -> str:
    return "—" if x is None else f"{x:.{digits}f}"


def _cell(key: str, value: object, content: str, numeric: bool = False) -> str:
    cls = ' class="num"' if numeric else ""
    return f'<td data-key="{key}" data-value="{_e(value)}"{cls}>{content}</td>'


def _row(r: dict) -> str:
    desc = f'<div class="desc">{_e(r["description"])}</div>' if r["description"] else ""
    if r["verified"]:
        lo, hi = r["remeasured_ci"] or (None, None)
        badge = (f'<span class="badge verified" title="re-measured on hidden seeds: 95% CI '
                 f'[{_fmt(lo)}, {_fmt(hi)}] holds the claimed score">verified</span>')
    else:
        badge = '<span class="badge unverified">unverified</span>'
    links = " ".join(
        f'<a href="{_e(u)}" rel="nofollow noopener noreferrer">{_e(_link_text(u, i))}</a>'
        for i, u in enumerate(r["links"]))
    iqm = f'{_fmt(r["iqm"])} [{_fmt(r["ci_low"])}, {_fmt(r["ci_high"])}]'
    engine = f'{r["backend"]} {r["backend_version"]}'
    cells = [
        _cell("rank", r["rank"], _e(r["rank"]), True),
        _cell("method", r["method"], f'{_e(r["method"])}{desc}'),
        _cell("iqm", repr(r["iqm"]), _e(iqm), True),
        _cell("poi", "" if r["poi"] is None else repr(r["poi"]), _e(_fmt(r["poi"])), True),
        _cell("engine", engine, _e(engine)),
        _cell("verified", int(r["verified"]), badge),
        _cell("date", r["date"], _e(r["date"])),
        _cell("links", len(r["links"]), links),
    ]
    return (f'<tr data-file="{_e(r["file"])}" title="{_e(r["file"])}: {r["seeds"]} seeds × '
            f'{r["eval_episodes"]} episodes, {r["train_episodes"]} training episodes">'
            + "".join(cells) + "</tr>")


def _link_text(url: str, i: int) -> str:
    from urllib.parse import urlsplit
    host = urlsplit(url).hostname or f"link {i + 1}"
    return host[:40]


def _header() -> str:
    out = []
    for k in COLUMNS:
        typ = ' data-type="number"' if k in _NUMERIC else ' data-type="text"'
        first = ' data-first="descending"' if k in _FIRST_DESC else ""
        sort = ' aria-sort="ascending"' if k == "rank" else ""
        out.append(f'<th data-key="{k}"{typ}{first}{sort}><button type="button">'
                   f'{_HEADERS[k]}</button></th>')
    return "<thead><tr>" + "".join(out) + "</tr></thead>"


def render_html(board: dict) -> str:
    """``index.html`` of ``board`` (the ``board.json`` data; module docstring)."""
    tasks = sorted({r["task"] for r in board["rows"]})
    parts = []
    for task in tasks:
        rows = [r for r in board["rows"] if r["task"] == task]
        img = board["curves"].get(task)
        fig = (f'<img class="curves" src="{_e(img)}" alt="Learning curves of {_e(task)}: IQM '
               f'success rate over training episodes">' if img else "")
        parts.append(
            f'<section class="task" id="task-{_e(task_slug(task))}" data-task="{_e(task)}">'
            f'<h2>{_e(task)}</h2>'
            f'<table class="board" data-task="{_e(task)}">{_header()}<tbody>'
            + "".join(_row(r) for r in rows) + f"</tbody></table>{fig}</section>")
    if not tasks:
        parts.append('<p class="empty">No valid submissions yet.</p>')
    if board["skipped"]:
        items = "".join(f'<li><code>{_e(s["file"])}</code>: {_e(s["reason"])}</li>'
                        for s in board["skipped"])
        parts.append(f'<section id="skipped"><h2>Skipped files</h2><ul>{items}</ul></section>')
    boot = board["bootstrap"]
    csp = (f"default-src 'none'; img-src 'self' data:; style-src {_csp_hash(_STYLE)}; "
           f"script-src {_csp_hash(_SCRIPT)}; base-uri 'none'; form-action 'none'")
    return (
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
        f'<meta http-equiv="Content-Security-Policy" content="{_e(csp)}">'
        '<meta name="viewport" content="width=device-width, initial-scale=1">'
        '<link rel="icon" href="data:,">'
        f"<title>ResBench leaderboard</title><style>{_STYLE}</style></head><body>"
        "<h1>ResBench leaderboard</h1>"
        f'<p class="about">Built {_e(board["built"])}. Score: success rate on the protocol\'s '
        f"held-out evaluation set per seed; IQM across seeds with its {boot['confidence']:.0%} "
        f"stratified-bootstrap CI ({_e(boot['reps'])} resamples, seed {_e(boot['seed'])}); "
        f"P(&gt; {_e(board['baseline'])}): probability of improvement over the "
        f"{_e(board['baseline'])} submission scored on the same episodes. <em>Verified</em>: the "
        f"submitted policy, re-run on hidden seeds, scored a CI that holds its claimed score. "
        f"Data: "
        f'<a href="board.json">board.json</a>.</p>'
        + "".join(parts) + f"<script>{_SCRIPT}</script></body></html>\n")


def curve_series(sub: Submission) -> tuple[list[int], list[float]]:
    """IQM across seeds of the success rate at each curve point (the union of the seeds'
    points; each uses the seeds that have it). A fixed method has one point, at its budget."""
    xs = sorted({c.train_episodes for s in sub.seeds for c in s.curve})
    ys = [stats.iqm([c.success_rate for s in sub.seeds for c in s.curve if c.train_episodes == x])
          for x in xs]
    return xs, ys


def write_curves(entries: list, rows: list, site: Path) -> dict[str, str]:
    """Draw ``site/curves/<task>.png`` per task; returns task → relative path."""
    from matplotlib import colormaps, rc_context
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    by_file = {e.file: e for e in entries}
    out: dict[str, str] = {}
    for task in sorted({r.task for r in rows}):
        task_rows = [r for r in rows if r.task == task]
        with rc_context({"text.parse_math": False, "text.usetex": False}):
            fig = Figure(figsize=(7.5, 4.2))
            FigureCanvasAgg(fig)
            ax = fig.subplots()
            fixed = []
            colors = colormaps["tab10"]
            for i, r in enumerate(task_rows[:MAX_LEGEND]):
                sub = by_file[r.file].sub
                label = f"{r.method[:40]} ({r.backend})"
                xs, ys = curve_series(sub)
                if sub.spec.method.learns and len(xs) > 1:
                    ax.plot(xs, ys, marker="o", markersize=3, label=label, color=colors(i % 10))
                else:
                    fixed.append((ys[-1], label, colors(i % 10)))
            for y, label, color in fixed:
                ax.axhline(y, linestyle="--", linewidth=1.2, label=label, color=color)
            ax.set_xlabel("training episodes")
            ax.set_ylabel("success rate (IQM across seeds)")
            ax.set_ylim(-0.03, 1.03)
            ax.set_title(task)
            ax.grid(alpha=0.3)
            ax.legend(fontsize=7, loc="lower right")
            fig.subplots_adjust(left=0.1, right=0.97, bottom=0.13, top=0.91)
            rel = f"curves/{task_slug(task)}.png"
            (site / "curves").mkdir(exist_ok=True)
            fig.savefig(site / rel, dpi=90)
        out[task] = rel
    return out
