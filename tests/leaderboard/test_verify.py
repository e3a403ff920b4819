"""``leaderboard verify``: a real learner's records → submission with its policy → validated →
re-measured on hidden seeds → the board's verified badge."""

from __future__ import annotations

import dataclasses
import json

import pytest

from resbench.cli import main
from resbench.leaderboard.verify import hidden_root, wilson_interval
from resbench.protocol import EVAL, HIDDEN, TRAIN, Protocol, episode_seed
from resbench.results.records import iter_records

SMALL = ["--set", "protocol.eval_episodes=3", "--set", "protocol.curve_episodes=1",
         "--set", "protocol.curve_every=1"]
TINY_SAC = ["--set", "method.learning_starts=2", "--set", "method.batch_size=4",
            "--set", "method.net_arch=[16,16]", "--set", "method.demos.n=4"]


def test_wilson_interval_against_hand_values():
    # 0 of 100: [0, z²/(n + z²)] = [0, 3.8415/103.8415] = [0, 0.0370]
    lo, hi = wilson_interval(0, 100)
    assert lo == 0.0 and hi == pytest.approx(3.8415 / 103.8415, abs=1e-4)
    # 50 of 100: centre 0.5, half = 1.96·√(0.0025 + 0.96/10⁴)/1.0384 = 0.0962
    lo, hi = wilson_interval(50, 100)
    assert (lo, hi) == pytest.approx((0.5 - 0.0962, 0.5 + 0.0962), abs=2e-4)
    assert wilson_interval(3, 3)[1] == 1.0        # a claim of exactly 1 (or 0) can be inside
    with pytest.raises(ValueError):
        wilson_interval(3, 2)


def test_hidden_seeds_depend_on_the_secret_and_are_disjoint_from_the_public_streams():
    a, b = b"s" * 16, b"t" * 16
    assert hidden_root(a, "block-insertion-v1", 0) != hidden_root(b, "block-insertion-v1", 0)
    assert hidden_root(a, "block-insertion-v1", 0) != hidden_root(a, "block-insertion-v1", 1)
    assert hidden_root(a, "block-insertion-v1", 0) == hidden_root(a, "block-insertion-v1", 0)
    hidden = Protocol().hidden_seeds(hidden_root(a, "block-insertion-v1", 0))
    public = {episode_seed(s, r, i) for s in (TRAIN, EVAL) for r in range(50) for i in range(60)}
    assert not set(hidden) & public
    assert all(s >> 56 == HIDDEN for s in hidden)


def test_submit_validate_verify_build(tmp_path, monkeypatch, capsys):
    from resbench.tasks import registry
    spec = registry["block-insertion-v1"]
    # The benchmark's task made short for the test: it is the registered default here.
    monkeypatch.setitem(registry, "block-insertion-v1",
                        dataclasses.replace(spec, config={"episode_seconds": 1.0}))
    runs = tmp_path / "runs"
    assert main(["run", "block-insertion", "residual-variance-gate", "--train-episodes", "2",
                 "--seeds", "0-2", "--out", str(runs)] + SMALL + TINY_SAC) == 0
    recs = sorted(p for p, _ in iter_records(runs))
    sub = tmp_path / "board" / "tiny.json"
    assert main(["submit", str(recs[0].parent), "--method-name", "tiny residual",
                 "--artifact", str(recs[0]), "--out", str(sub)]) == 0
    assert main(["leaderboard", "validate", str(sub)]) == 0
    secret = tmp_path / "secret"
    secret.write_bytes(b"0123456789abcdef-operator")
    ver = tmp_path / "verifications.json"
    capsys.readouterr()
    assert main(["leaderboard", "verify", str(sub), "--secret-file", str(secret),
                 "--out", str(ver)]) == 0
    entry = json.loads(ver.read_text())["tiny.json"]
    assert entry["hidden_episodes"] == 2 * 3 and entry["seed"] == 0
    lo, hi = entry["remeasured_ci"]
    assert entry["verified"] == (lo <= entry["claimed"] <= hi)
    claimed0 = json.loads(recs[0].read_text())["success_rate"]
    assert entry["claimed"] == claimed0
    site = tmp_path / "site"
    assert main(["leaderboard", "build", str(sub.parent), "--out", str(site),
                 "--verifications", str(ver)]) == 0
    [row] = json.loads((site / "board.json").read_text())["rows"]
    assert row["verified"] == entry["verified"] and row["method"] == "tiny residual"

    # No secret: exit 2, one line, nothing written.
    monkeypatch.delenv("RESBENCH_BOARD_SECRET", raising=False)
    capsys.readouterr()
    assert main(["leaderboard", "verify", str(sub), "--out", str(tmp_path / "v2.json")]) == 2
    assert "secret" in capsys.readouterr().err and not (tmp_path / "v2.json").exists()

    # On the benchmark's real task (12 s episodes) this submission is not on the board's task.
    monkeypatch.setitem(registry, "block-insertion-v1", spec)
    assert main(["leaderboard", "verify", str(sub), "--secret-file", str(secret),
                 "--out", str(tmp_path / "v3.json")]) == 2
    assert "not the benchmark's" in capsys.readouterr().err
