"""Screenshot of a built leaderboard in headless Chromium (Debian's ``chromium``, via playwright).

    python scripts/board_screenshot.py SITE_DIR OUT.png

Serves SITE_DIR on a local port (as ``python -m http.server`` would), loads ``index.html`` with
every request to another host blocked, and saves a full-page PNG. Exits 2 with a message when
Chromium or playwright is missing.
"""

from __future__ import annotations

import argparse
import functools
import os
import shutil
import sys
import tempfile
import threading
from http.server import SimpleHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync"]


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("site", type=Path)
    p.add_argument("out", type=Path)
    args = p.parse_args()
    chromium = os.environ.get("RESBENCH_CHROMIUM") or shutil.which("chromium") or \
        "/usr/bin/chromium"
    if not (args.site / "index.html").is_file():
        print(f"error: {args.site} holds no index.html (benchmark leaderboard build)",
              file=sys.stderr)
        return 2
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        print("error: playwright is not installed (pip install playwright)", file=sys.stderr)
        return 2
    if not os.access(chromium, os.X_OK):
        print("error: no Chromium: apt-get install chromium (as root) or set RESBENCH_CHROMIUM",
              file=sys.stderr)
        return 2
    handler = functools.partial(SimpleHTTPRequestHandler, directory=str(args.site))
    server = ThreadingHTTPServer(("127.0.0.1", 0), handler)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    base = f"http://127.0.0.1:{server.server_address[1]}/"
    try:
        with sync_playwright() as pw, tempfile.TemporaryDirectory() as profile:
            ctx = pw.chromium.launch_persistent_context(
                profile, executable_path=chromium, args=FLAGS, headless=True,
                viewport={"width": 1280, "height": 900})
            page = ctx.new_page()
            page.route("**/*", lambda r: r.continue_() if r.request.url.startswith(base)
                       else r.abort())
            page.goto(base + "index.html", wait_until="networkidle")
            args.out.parent.mkdir(parents=True, exist_ok=True)
            page.screenshot(path=str(args.out), full_page=True)
            ctx.close()
    finally:
        server.shutdown()
    print(f"screenshot -> {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
