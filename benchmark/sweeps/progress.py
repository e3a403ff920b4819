"""What a sweep prints: one line per finished cell and an overall bar with an ETA."""

from __future__ import annotations

import sys
import time
from typing import TextIO

from resbench.sweeps.executors import CellOutcome


def _fmt_s(s: float) -> str:
    s = int(round(s))
    return f"{s // 3600}:{s % 3600 // 60:02d}:{s % 60:02d}"


class Progress:
    """One line per finished cell and an overall bar with an ETA.

    A tqdm bar when ``stream`` is a terminal, plain lines (each with its ETA) otherwise.
    """

    def __init__(self, stream: TextIO | None = None, use_tqdm: bool | None = None) -> None:
        self.stream: TextIO = stream if stream is not None else sys.stderr
        """Where lines go (stderr by default)."""
        self.use_tqdm: bool = self.stream.isatty() if use_tqdm is None else use_tqdm
        """Draw a tqdm bar (default: when ``stream`` is a terminal)."""
        self._bar = None
        self._total = 0
        self._done = 0
        self._t0 = time.monotonic()

    def note(self, msg: str) -> None:
        """Print one line (above the bar, if any)."""
        if self._bar is not None:
            self._bar.write(msg, file=self.stream)
        else:
            print(msg, file=self.stream, flush=True)

    def start(self, total: int) -> None:
        """``total`` cells are about to run."""
        self._total, self._done, self._t0 = total, 0, time.monotonic()
        if self.use_tqdm and total:
            from tqdm import tqdm
            self._bar = tqdm(total=total, file=self.stream, unit="cell", dynamic_ncols=True)

    def cell_done(self, record: dict, outcome: CellOutcome) -> None:
        """One cell finished with ``record``."""
        self._done += 1
        width = len(str(self._total))
        if record["status"] == "ok":
            what = f"ok      success {record['success_rate']:.2f}"
        else:
            err = record["error"]
            what = f"FAILED  {err['type']}: {err['message'].splitlines()[0][:160]}"
        host = f" on {outcome.host}" if outcome.host else ""
        line = (f"[{self._done:>{width}}/{self._total}] {outcome.cell.cell.key}  {what}  "
                f"({outcome.wall_time_s:.1f} s{host})")
        if self._bar is None:
            elapsed = time.monotonic() - self._t0
            eta = elapsed / self._done * (self._total - self._done)
            line += f"  eta {_fmt_s(eta)}"
            self.note(line)
        else:
            self.note(line)
            self._bar.update(1)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None
