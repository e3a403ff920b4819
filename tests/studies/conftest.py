"""The studies' tests run their cells with the sweep tests' fake cell functions
(``tests/benchmark/fake_cells.py``, named ``"fake_cells:NAME"``): that folder goes on
``sys.path``, which the executors forward to their workers."""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmark"))
