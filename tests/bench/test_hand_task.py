"""``benchmark bench hand-task``: a short real run writes the result file atomically, and a rerun
with ``--skip-teacher --skip-speed`` keeps those rows."""

from __future__ import annotations

import json

from resbench.bench.hand_task import NOISES, result_path
from resbench.cli import main


def test_a_short_run_writes_every_row_and_a_rerun_keeps_the_skipped_ones(tmp_path, capsys):
    out = tmp_path / "hand"
    args = ["bench", "hand-task", "trigger-lever", "--backend", "pybullet", "--episodes", "1",
            "--out", str(out)]
    assert main(args) == 0
    printed = capsys.readouterr().out.splitlines()
    assert [line.split(":")[0] for line in printed] == \
        [f"trigger-lever-v1 pybullet noise {n}" for n in NOISES] + ["speed"]
    path = result_path(out, "trigger-lever-v1", "pybullet")
    first = json.loads(path.read_text())
    assert first["task"] == "trigger-lever-v1" and first["backend"] == "pybullet"
    assert [r["noise"] for r in first["teacher"]] == list(NOISES)
    assert all(r["episodes"] == 1 and r["success_rate"] in (0.0, 1.0) for r in first["teacher"])
    assert first["teacher"][0]["success_rate"] == 1.0          # the noise-free teacher succeeds
    assert first["speed"]["env_steps_per_s"] > 0 and first["speed"]["raw_steps_per_s"] > 0
    assert not [p for p in out.iterdir() if p.name.startswith(".")]    # no temp file left

    assert main(args + ["--skip-teacher", "--skip-speed"]) == 0
    again = json.loads(path.read_text())
    assert again["teacher"] == first["teacher"] and again["speed"] == first["speed"]
    assert again["frame"] == first["frame"]
