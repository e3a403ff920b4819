"""The board's page and curve images, drawn from the ``board.json`` data only.

``render_html(board)`` returns ``index.html``: a list of links to the sections, then one section
per task × engine (``id="<task>--<engine>"``, linkable) holding the ranked table of its verified
rows and, apart from it, the table of the rows that failed or were never verified (never ranked),
then the section's learning curves. Columns: rank, method, score (re-measured IQM [95 % CI]),
claim (claimed IQM [95 % CI]), P(> promp), verified state and date (one line), links; sortable
by clicking a header. Tables scroll inside their own container, so the page itself fits a
420 px-wide screen. Everything taken from a submission is escaped (``html.escape``); links are
http(s) URLs (the schema refuses others). The page needs nothing else: no external asset, no
server (it works from ``file://`` and from ``python -m http.server``); its inline script and style
are the only ones allowed to run, by a Content-Security-Policy naming their SHA-256.

Markup the browser test relies on: ``<section class="board-section" id=ID data-task=TASK
data-engine=ENGINE>``; ``<table class="board" data-task=TASK data-engine=ENGINE
data-status="verified|unverified">``; each body row ``<tr data-file=FILE data-verification=V>``
with one ``<td data-key=KEY data-value=VALUE>`` per column, KEY one of ``COLUMNS``, VALUE the
number or text sorted on (empty when there is none); each header ``<th data-key=KEY
aria-sort=...>`` holds a ``<button>``; ``<img class="curves">`` carries ``data-legend`` (the
legend's box) and ``data-ends`` (the lines' last points), in the image's pixels.

``write_curves`` draws ``curves/<task>--<engine>.png`` with matplotlib's Agg canvas (no display,
no global pyplot state): per submission the IQM across seeds of the claimed success rate at each
curve point; a fixed method is a dashed horizontal line at its score. The legend sits below the
axes, outside them, so it covers no line.
"""

from __future__ import annotations

import base64
import hashlib
import html
import json
import re
from pathlib import Path

from resbench.leaderboard.schema import Submission
from resbench.results import stats

COLUMNS = ("rank", "method", "score", "claim", "poi", "verified", "links")
_HEADERS = {"rank": "#", "method": "Method", "score": "Score [95% CI]",
            "claim": "Claim [95% CI]", "poi": "P(&gt; promp)", "verified": "Verified",
            "links": "Links"}
_NUMERIC = {"rank", "score", "claim", "poi"}
_FIRST_DESC = {"score", "claim", "poi", "verified"}
"""Columns whose first click sorts high to low."""
MAX_LEGEND = 20

_STYLE = """
*, *::before, *::after { box-sizing: border-box; }
body { font-family: system-ui, sans-serif; margin: 1.5em auto; padding: 0 1em; max-width: 72em;
       color: #222; }
h1 { font-size: 1.6em; } h2 { font-size: 1.25em; margin-top: 1.6em; } h3 { font-size: 1em; }
p, li { overflow-wrap: anywhere; }
nav ul { padding-left: 1.2em; }
.scroll { overflow-x: auto; max-width: 100%; margin: 0 0 1em 0; }
table.board { border-collapse: collapse; min-width: 100%; }
th, td { border-bottom: 1px solid #ddd; padding: 0.35em 0.6em; text-align: left;
         vertical-align: top; }
th { white-space: nowrap; }
th button { font: inherit; font-weight: bold; background: none; border: none; cursor: pointer;
            padding: 0; }
th[aria-sort="ascending"] button::after { content: " \\25B2"; }
th[aria-sort="descending"] button::after { content: " \\25BC"; }
td.num, td.state { font-variant-numeric: tabular-nums; white-space: nowrap; }
td.method { min-width: 9em; }
.desc { color: #666; font-size: 0.85em; }
.badge { border-radius: 0.8em; padding: 0.1em 0.6em; font-size: 0.85em; white-space: nowrap; }
.badge.verified { background: #d4f4dd; color: #135e2b; }
.badge.failed { background: #fde2e1; color: #8a1c12; }
.badge.none { background: #eee; color: #555; }
.apart { color: #555; font-size: 0.9em; }
img.curves { max-width: 100%; height: auto; display: block; }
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


def section_id(task: str, engine: str) -> str:
    """The anchor of the task × engine section (ids are ``[a-z0-9-]`` already)."""
    return f"{task_slug(task)}--{task_slug(engine)}"


def _ci(x: float | None, ci: list[float] | None) -> str:
    return "—" if x is None else f"{_fmt(x)} [{_fmt(ci[0])}, {_fmt(ci[1])}]"


_STATE = {"verified": "✓ verified", "failed": "✗ failed", "none": "not verified"}


def _row(r: dict) -> str:
    desc = f'<div class="desc">{_e(r["description"])}</div>' if r["description"] else ""
    state = r["verification"]
    if state == "none":
        title = ("no policies: claims only" if not r["has_policies"] else
                 "policies included, not re-measured yet")
    else:
        title = (f"each seed's policy re-run on {r['hidden_episodes']} hidden episodes: the "
                 f"claims " + ("agree" if state == "verified" else "disagree"))
    when = f" {_e(r['checked'])}" if r["checked"] else ""
    badge = f'<span class="badge {state}" title="{_e(title)}">{_STATE[state]}</span>{when}'
    links = " ".join(
        f'<a href="{_e(u)}" rel="nofollow noopener noreferrer">{_e(_link_text(u, i))}</a>'
        for i, u in enumerate(r["links"]))
    cells = [
        _cell("rank", "" if r["rank"] is None else r["rank"],
              "—" if r["rank"] is None else _e(r["rank"]), "num"),
        _cell("method", r["method"], f'{_e(r["method"])}{desc}', "method"),
        _cell("score", "" if r["score"] is None else repr(r["score"]),
              _e(_ci(r["score"], r["score_ci"])), "num"),
        _cell("claim", repr(r["claim"]), _e(_ci(r["claim"], r["claim_ci"])), "num"),
        _cell("poi", "" if r["poi"] is None else repr(r["poi"]), _e(_fmt(r["poi"])), "num"),
        _cell("verified", state, badge, "state"),
        _cell("links", len(r["links"]), links),
    ]
    return (f'<tr data-file="{_e(r["file"])}" data-verification="{state}" '
            f'title="{_e(r["file"])}: {r["seeds"]} seeds × {r["eval_episodes"]} episodes, '
            f'{r["train_episodes"]} training episodes">' + "".join(cells) + "</tr>")


def _cell(key: str, value: object, content: str, cls: str = "") -> str:
    c = f' class="{cls}"' if cls else ""
    return f'<td data-key="{key}" data-value="{_e(value)}"{c}>{content}</td>'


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


def _table(task: str, engine: str, status: str, rows: list[dict]) -> str:
    return (f'<div class="scroll"><table class="board" data-task="{_e(task)}" '
            f'data-engine="{_e(engine)}" data-status="{status}">{_header()}<tbody>'
            + "".join(_row(r) for r in rows) + "</tbody></table></div>")


def _section(task: str, engine: str, rows: list[dict], curve: dict | None) -> str:
    sid = section_id(task, engine)
    ranked = [r for r in rows if r["verification"] == "verified"]
    apart = [r for r in rows if r["verification"] != "verified"]
    versions = sorted({r["backend_version"] for r in rows})
    parts = [f'<section class="board-section" id="{_e(sid)}" data-task="{_e(task)}" '
             f'data-engine="{_e(engine)}"><h2><a href="#{_e(sid)}">{_e(task)} · {_e(engine)}'
             f'</a></h2><p class="apart">{_e(engine)} {_e(", ".join(versions))}; ranked by the '
             f're-measured score.</p>']
    parts.append(_table(task, engine, "verified", ranked) if ranked else
                 '<p class="apart">No verified entry yet.</p>')
    if apart:
        parts.append('<h3>Not verified: claims only, not ranked</h3>'
                     + _table(task, engine, "unverified", apart))
    if curve:
        parts.append(f'<img class="curves" src="{_e(curve["src"])}" width="{curve["size"][0]}" '
                     f'height="{curve["size"][1]}" data-legend="{_e(json.dumps(curve["legend"]))}"'
                     f' data-ends="{_e(json.dumps(curve["ends"]))}" alt="Learning curves of '
                     f'{_e(task)} on {_e(engine)}: IQM claimed success rate over training '
                     f'episodes">')
    return "".join(parts) + "</section>"


def render_html(board: dict) -> str:
    """``index.html`` of ``board`` (the ``board.json`` data; module docstring)."""
    keys = sorted({(r["task"], r["backend"]) for r in board["rows"]})
    parts = []
    if keys:
        items = "".join(f'<li><a href="#{_e(section_id(t, b))}">{_e(t)} · {_e(b)}</a></li>'
                        for t, b in keys)
        parts.append(f'<nav><ul>{items}</ul></nav>')
    for task, engine in keys:
        rows = [r for r in board["rows"] if (r["task"], r["backend"]) == (task, engine)]
        parts.append(_section(task, engine, rows, board["curves"].get(section_id(task, engine))))
    if not keys:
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
        f'<p class="about">Built {_e(board["built"])}. <em>Score</em>: each seed\'s policy '
        f"re-run by the board operator on hidden episodes; IQM of those success rates across "
        f"seeds with its {boot['confidence']:.0%} stratified-bootstrap CI ({_e(boot['reps'])} "
        f"resamples, seed {_e(boot['seed'])}). <em>Claim</em>: the same on the protocol's "
        f"public evaluation set, as submitted. <em>Verified</em>: the claims of all seeds agree "
        f"with the re-measurements ({_e(board['test'])}). Only verified entries are ranked; "
        f"the others are listed apart. P(&gt; {_e(board['baseline'])}): probability of "
        f"improvement of the claims over the {_e(board['baseline'])} submission scored on the "
        f'same episodes. Data: <a href="board.json">board.json</a>.</p>'
        + "".join(parts) + f"<script>{_SCRIPT}</script></body></html>\n")


def curve_series(sub: Submission) -> tuple[list[int], list[float]]:
    """IQM across seeds of the success rate at each curve point (the union of the seeds'
    points; each uses the seeds that have it). A fixed method has one point, at its budget."""
    xs = sorted({c.train_episodes for s in sub.seeds for c in s.curve})
    ys = [stats.iqm([c.success_rate for s in sub.seeds for c in s.curve if c.train_episodes == x])
          for x in xs]
    return xs, ys


def write_curves(entries: list, rows: list, site: Path) -> dict[str, dict]:
    """Draw ``site/curves/<task>--<engine>.png`` per section; returns section id → ``{"src",
    "size": [w, h], "legend": [x0, y0, x1, y1], "ends": [[x, y], ...]}`` (image pixels, origin
    top left: the legend's box and each line's last point)."""
    from matplotlib import colormaps, rc_context
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    by_file = {e.file: e for e in entries}
    out: dict[str, dict] = {}
    dpi = 90
    for task, engine in sorted({(r.task, r.backend) for r in rows}):
        sec_rows = [r for r in rows if (r.task, r.backend) == (task, engine)][:MAX_LEGEND]
        n_legend_rows = (len(sec_rows) + 1) // 2
        height = 3.4 + 0.22 * n_legend_rows
        with rc_context({"text.parse_math": False, "text.usetex": False}):
            fig = Figure(figsize=(7.0, height), dpi=dpi)
            canvas = FigureCanvasAgg(fig)
            legend_h = (0.22 * n_legend_rows + 0.35) / height
            ax = fig.add_axes((0.1, legend_h + 0.12 / height * 3, 0.87,
                               1 - legend_h - 0.12 / height * 3 - 0.3 / height))
            colors = colormaps["tab10"]
            ends = []
            for i, r in enumerate(sec_rows):
                sub = by_file[r.file].sub
                label = f"{r.method[:40]}" + ("" if r.verification == "verified" else
                                               " (not verified)")
                xs, ys = curve_series(sub)
                if sub.spec.method.learns and len(xs) > 1:
                    ax.plot(xs, ys, marker="o", markersize=3, label=label, color=colors(i % 10))
                    ends.append((xs[-1], ys[-1]))
                else:
                    ax.axhline(ys[-1], linestyle="--", linewidth=1.2, label=label,
                               color=colors(i % 10))
                    ends.append(("right", ys[-1]))
            ax.set_xlabel("training episodes")
            ax.set_ylabel("success (IQM of claims)")
            ax.set_ylim(-0.03, 1.03)
            ax.set_title(f"{task} · {engine}")
            ax.grid(alpha=0.3)
            legend = fig.legend(loc="lower center", bbox_to_anchor=(0.5, 0.01), ncol=2,
                                fontsize=8, frameon=True)
            canvas.draw()
            w, h = canvas.get_width_height()
            box = legend.get_window_extent()
            pts = [ax.transData.transform((ax.get_xlim()[1] if x == "right" else x, y))
                   for x, y in ends]
            rel = f"curves/{section_id(task, engine)}.png"
            (site / "curves").mkdir(exist_ok=True)
            fig.savefig(site / rel, dpi=dpi)
        out[section_id(task, engine)] = {
            "src": rel, "size": [w, h],
            "legend": [round(box.x0, 1), round(h - box.y1, 1), round(box.x1, 1),
                       round(h - box.y0, 1)],
            "ends": [[round(float(px), 1), round(h - float(py), 1)] for px, py in pts]}
    return out
