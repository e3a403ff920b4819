"""``leaderboard verify``: every seed re-measured on its own hidden episodes, one test over all
seeds (hand-computed p-values, Holm, the cheats of issue 36, the false-alarm rate by
simulation), exit codes 0 / 1 / 2, and a real learner's records → submission with every seed's
policy → validated → re-measured → the board."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
from pydantic import ValidationError

import leaderboard_helpers as lh
from resbench.cli import main
from resbench.leaderboard import verify
from resbench.leaderboard.agreement import (ALPHA, SeedCounts, agreement, holm, pooled_p_value,
                                            seed_p_value)
from resbench.leaderboard.power import simulate
from resbench.leaderboard.verifications import VerificationEntry
from resbench.leaderboard.verify import hidden_root, wilson_interval
from resbench.protocol import EVAL, HIDDEN, TRAIN, Protocol, episode_seed
from resbench.results.records import iter_records

SECRET = b"0123456789abcdef-operator"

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


def test_hidden_seeds_depend_on_the_secret_the_seed_and_are_disjoint_from_the_public():
    a, b = b"s" * 16, b"t" * 16
    t = "block-insertion-v1"
    assert hidden_root(a, t, 0, 0) != hidden_root(b, t, 0, 0)
    assert hidden_root(a, t, 0, 0) != hidden_root(a, t, 0, 1)
    assert hidden_root(a, t, 0, 0) != hidden_root(a, t, 1, 0)         # each seed its own
    assert hidden_root(a, t, 0, 0) == hidden_root(a, t, 0, 0)
    hidden = Protocol().hidden_seeds(hidden_root(a, t, 0, 0))
    public = {episode_seed(s, r, i) for s in (TRAIN, EVAL) for r in range(50) for i in range(60)}
    assert not set(hidden) & public
    assert all(s >> 56 == HIDDEN for s in hidden)


# ------------------------------------------------------------------------------ the test
def test_fisher_p_value_by_hand():
    # k = 3 of n = 5 claimed, m = 1 of M = 5 re-measured: s = 4 of N = 10.
    # P(K >= 3) = [C(4,3) C(6,2) + C(4,4) C(6,1)] / C(10,5) = (60 + 6) / 252; two-sided: x2
    assert seed_p_value(SeedCounts(0, 3, 5, 1, 5)) == pytest.approx(2 * 66 / 252)
    assert seed_p_value(SeedCounts(0, 2, 4, 2, 4)) == 1.0              # the middle: no evidence


def test_pooled_p_value_of_one_seed_is_fisher_s():
    c = SeedCounts(0, 9, 20, 3, 20)
    assert pooled_p_value([c]) == pytest.approx(seed_p_value(c))


def test_holm_by_hand():
    # m = 4, alpha 0.05: 0.01 <= 0.05/4, 0.016 <= 0.05/3, 0.03 > 0.05/2 -> stop
    assert holm([0.03, 0.01, 0.2, 0.016]) == [False, True, False, True]
    assert holm([0.026, 0.5]) == [False, False]                        # 0.026 > 0.05 / 2
    assert holm([0.0249, 0.5]) == [True, False]                        # 0.0249 <= 0.025


RATES = (0.46, 0.64, 0.86, 0.80, 0.50)
"""The block-insertion study's variance-gate seeds on PyBullet (results/README.md)."""


def _counts(claims, rates, hidden=200):
    """Seeds whose re-measurement is exactly their true rate (the typical outcome)."""
    return [SeedCounts(i, k, 50, round(p * hidden), hidden)
            for i, (k, p) in enumerate(zip(claims, rates))]


def test_honest_claims_agree():
    a = agreement(_counts([round(p * 50) for p in RATES], RATES))
    assert a.verified and a.rejected_seeds == () and not a.pooled_rejected


def test_partial_inflation_is_caught_and_its_seeds_named():
    """Issue 36's cheat: seed 0 honest at a true 0.13, seeds 1 and 2 claimed at 0.9."""
    a = agreement(_counts([7, 45, 45], [0.13] * 3))
    assert not a.verified and a.rejected_seeds == (1, 2) and a.pooled_rejected


def test_raising_every_seed_by_a_tenth_is_caught_by_the_pooled_test():
    """+5 of 50 on every seed: no seed's own test rejects (p 0.07–0.27), the pooled one does
    (p ≈ 0.0016 < 0.05 / 6). At the typical re-measurement; over random ones it is caught only
    in ≈ 75 % of trials (test_false_alarm_rate_and_power_by_simulation)."""
    a = agreement(_counts([min(50, round(p * 50) + 5) for p in RATES], RATES))
    assert not a.verified and a.rejected_seeds == () and a.pooled_rejected
    assert min(a.seed_p) > 0.05 and a.pooled_p < 0.05 / 6


def test_a_policy_better_than_its_claims_is_caught_too():
    """A policy trained beyond the budget scores above its claims: two-sided tests catch it."""
    a = agreement(_counts([round(p * 50) for p in (0.2, 0.2, 0.2)], (0.6, 0.6, 0.6)))
    assert not a.verified


def test_false_alarm_rate_and_power_by_simulation():
    """A small, seeded run of ``resbench.leaderboard.power`` (the full table:
    results/leaderboard/verify_power.json): honest submissions are rarely refused, the partial
    cheat always, the +0.1 cheat often but not reliably."""
    rng = np.random.default_rng(0)
    honest = simulate(RATES, 50, 200, 300, rng, "honest")
    partial = simulate((0.13,) * 3, 50, 200, 100, rng, "partial")
    plus10 = simulate(RATES, 50, 200, 300, rng, "plus10")
    assert honest.rate <= ALPHA + 0.01, honest                # at most 5 % by construction
    assert partial.rate == 1.0
    assert 0.6 <= plus10.rate <= 0.9, plus10
    print(f"simulated: false alarms {honest.rate:.3f}, partial caught {partial.rate:.3f}, "
          f"+0.1 caught {plus10.rate:.3f}")


# ------------------------------------------------------------- verify with a simulated policy
def _submission(tmp_path, claims: list[int], name="sub"):
    """A submission whose seed i claims claims[i] of 50 public successes, with policies."""
    recs = lh.records("residual-always", [[1] * k + [0] * (50 - k) for k in claims])
    return lh.write_sub(tmp_path / name, recs, policies=lh.checkpoints(tmp_path / f"{name}-ck",
                                                                       recs))


def _policy_with_rates(rates):
    """A runner whose seed s's policy succeeds on exactly ``rates[s]`` of its episodes."""
    def run(sub, folder, seed, reset_seeds):
        n = round(rates[seed] * len(reset_seeds))
        return [True] * n + [False] * (len(reset_seeds) - n)
    return run


@pytest.fixture
def standard_task(monkeypatch):
    """The synthetic records' task config is not the benchmark's: accept it here."""
    monkeypatch.setattr(verify, "_standard_task", lambda sub: None)


def test_verify_re_measures_every_seed(tmp_path, standard_task):
    sub = _submission(tmp_path, [23, 32, 43])
    seen = []

    def run(s, folder, seed, reset_seeds):
        seen.append((seed, len(reset_seeds), reset_seeds[0]))
        return _policy_with_rates({0: 0.46, 1: 0.64, 2: 0.86})(s, folder, seed, reset_seeds)
    entry = verify.verify_submission(sub, SECRET, runner=run)
    # per seed its public episodes replayed, then its own 200 hidden ones
    assert [(s, n) for s, n, _ in seen] == [(0, 50), (0, 200), (1, 50), (1, 200), (2, 50),
                                            (2, 200)]
    assert len({first for _, n, first in seen if n == 200}) == 3       # own hidden episodes
    assert entry["verified"] and [c["hidden_successes"] for c in entry["seeds"]] == [92, 128, 172]
    assert [c["replay_mismatches"] for c in entry["seeds"]] == [0, 0, 0]
    VerificationEntry.model_validate(entry)


def _deterministic_policy(rates):
    """A runner whose seed s's policy succeeds on a fixed subset of reset seeds (a hash of the
    reset seed below ``rates[s]``): deterministic, as the suite's evaluation is."""
    import hashlib

    def succeeds(seed, reset):
        h = hashlib.sha256(f"{seed}/{reset}".encode()).digest()
        return int.from_bytes(h[:4], "big") / 2 ** 32 < rates[seed]

    def run(sub, folder, seed, reset_seeds):
        return [succeeds(seed, r) for r in reset_seeds]
    return run, succeeds


def _claiming(tmp_path, rates, inflate=0, name="det"):
    """A submission whose claims are the deterministic policy's own outcomes on the public
    episodes, with ``inflate`` of each seed's failures claimed as successes."""
    from resbench.protocol import Protocol
    _, succeeds = _deterministic_policy(rates)
    outcomes = []
    for seed in sorted(rates):
        o = [int(succeeds(seed, r)) for r in Protocol().eval_seeds(seed)]
        for i in [i for i, x in enumerate(o) if not x][:inflate]:
            o[i] = 1
        outcomes.append(o)
    recs = lh.records("residual-always", outcomes)
    return lh.write_sub(tmp_path / name, recs,
                        policies=lh.checkpoints(tmp_path / f"{name}-ck", recs))


def test_the_public_replay_catches_a_small_inflation_of_every_seed(tmp_path, standard_task):
    """The +0.1 cheat (5 failures of every seed claimed as successes), which the statistical
    test alone catches in 42–89 % of trials, is caught by the replay of the public episodes;
    the honest claims of the same policy replay exactly, and one flipped episode a seed (the
    tolerance) still verifies."""
    rates = {0: 0.13, 1: 0.5, 2: 0.7}
    run, _ = _deterministic_policy(rates)
    honest = verify.verify_submission(_claiming(tmp_path, rates, 0, "honest"), SECRET,
                                      runner=run)
    assert honest["verified"] and [c["replay_mismatches"] for c in honest["seeds"]] == [0, 0, 0]
    assert "replay as claimed" in honest["detail"]
    cheat = verify.verify_submission(_claiming(tmp_path, rates, 5, "cheat"), SECRET, runner=run)
    assert not cheat["verified"]
    assert [c["replay_mismatches"] for c in cheat["seeds"]] == [5, 5, 5]
    assert "do not replay as claimed: seed 0 on 5 of 50, seed 1 on 5 of 50, seed 2 on 5 of 50" \
        in cheat["detail"]
    one = verify.verify_submission(_claiming(tmp_path, rates, 1, "one"), SECRET, runner=run)
    assert [c["replay_mismatches"] for c in one["seeds"]] == [1, 1, 1]
    assert one["verified"] == all(not c["rejected"] for c in one["seeds"]) and one["verified"]
    for e in (honest, cheat, one):
        VerificationEntry.model_validate(e)
    with pytest.raises(ValidationError, match="what the test decides"):
        VerificationEntry.model_validate({**cheat, "verified": True})
    old = {**honest, "seeds": [{k: v for k, v in c.items() if k != "replay_mismatches"}
                               for c in honest["seeds"]]}
    with pytest.raises(ValidationError, match="what the test decides"):
        VerificationEntry.model_validate(old)          # no replay recorded: not verified


def test_verify_refuses_the_partial_cheat(tmp_path, standard_task):
    sub = _submission(tmp_path, [7, 45, 45])
    entry = verify.verify_submission(sub, SECRET, runner=_policy_with_rates({0: 0.13, 1: 0.13,
                                                                            2: 0.13}))
    assert not entry["verified"]
    assert [c["rejected"] for c in entry["seeds"]] == [False, True, True]
    assert "disagree: seed 1, seed 2, pooled over the seeds" in entry["detail"]


def test_verify_exit_codes(tmp_path, standard_task, monkeypatch, capsys):
    secret = tmp_path / "secret"
    secret.write_bytes(SECRET)
    out = tmp_path / "ver.json"
    honest = _submission(tmp_path, [23, 32, 43], "honest")
    cheat = _submission(tmp_path, [23, 45, 45], "cheat")
    rates = {0: 0.46, 1: 0.64, 2: 0.86}
    monkeypatch.setattr(verify, "run_policy",
                        lambda s, f, seed, seeds, progress=None:
                        _policy_with_rates(rates)(s, f, seed, seeds))
    args = ["leaderboard", "verify", "--secret-file", str(secret), "--out", str(out)]
    assert main(args[:2] + [str(honest)] + args[2:] + ["--key", "honest.json"]) == 0
    assert main(args[:2] + [str(cheat)] + args[2:] + ["--key", "cheat.json"]) == 1
    got = json.loads(out.read_text())
    assert got["honest.json"]["verified"] is True and got["cheat.json"]["verified"] is False
    assert "NOT verified" in capsys.readouterr().out
    bare = lh.write_sub(tmp_path / "bare", lh.records("residual-always", [[1] * 5 + [0] * 45] * 3))
    assert main(args[:2] + [str(bare)] + args[2:]) == 2
    assert "carries no policies" in capsys.readouterr().err
    assert sorted(json.loads(out.read_text())) == ["cheat.json", "honest.json"]


def test_a_hand_edited_verified_entry_is_refused(tmp_path, standard_task):
    sub = _submission(tmp_path, [7, 45, 45])
    entry = verify.verify_submission(sub, SECRET, runner=_policy_with_rates({0: .13, 1: .13,
                                                                            2: .13}))
    with pytest.raises(ValidationError, match="what the test decides"):
        VerificationEntry.model_validate({**entry, "verified": True})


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
                 "--policies", "--out", str(sub)]) == 0
    assert main(["leaderboard", "validate", str(sub)]) == 0
    secret = tmp_path / "secret"
    secret.write_bytes(SECRET)
    ver = tmp_path / "verifications.json"
    capsys.readouterr()
    rc = main(["leaderboard", "verify", str(sub), "--secret-file", str(secret),
               "--hidden-sets", "2", "--out", str(ver)])
    entry = json.loads(ver.read_text())["tiny.json"]
    assert rc == (0 if entry["verified"] else 1), capsys.readouterr()
    assert [c["seed"] for c in entry["seeds"]] == [0, 1, 2]
    assert all(c["hidden_episodes"] == 2 * 3 for c in entry["seeds"])
    # the real policies replay their claimed public episodes exactly (evaluation is
    # deterministic): the replay that catches small inflations costs honest entries nothing
    assert [c["replay_mismatches"] for c in entry["seeds"]] == [0, 0, 0]
    claimed = [round(json.loads(p.read_text())["success_rate"] * 3) for p in recs]
    assert [c["claimed_successes"] for c in entry["seeds"]] == claimed
    site = tmp_path / "site"
    assert main(["leaderboard", "build", str(sub.parent), "--out", str(site),
                 "--verifications", str(ver)]) == 0
    [row] = json.loads((site / "board.json").read_text())["rows"]
    assert row["verification"] == ("verified" if entry["verified"] else "failed")
    assert row["method"] == "tiny residual"
    want = np.mean(sorted(c["hidden_successes"] / 6 for c in entry["seeds"])[1:2])
    assert row["score"] == pytest.approx(want)     # IQM of 3 seeds: the middle one

    # A submission made before the neutral task fields existed (solver iterations, the
    # perturbations' fields) is the same task: it verifies as the same entry, no internal error.
    from resbench.cell import NEUTRAL_TASK_FIELDS
    from resbench.leaderboard.schema import ResolvedSpec, spec_hash
    import shutil
    shutil.copytree(sub.parent, tmp_path / "old-board")
    old = tmp_path / "old-board" / "old.json"
    d = json.loads(sub.read_text())
    for k in NEUTRAL_TASK_FIELDS:
        d["spec"]["task"]["config"].pop(k, None)
    before, d["task"]["spec_hash"] = d["task"]["spec_hash"], spec_hash(
        ResolvedSpec.model_validate(d["spec"]))
    old.write_text(json.dumps(d))
    for s in d["seeds"]:                   # each policy names the spec it was trained on
        meta = json.loads((old.parent / f"seed-{s['seed']}" / "policy.json").read_text())
        meta = {k: d["task"]["spec_hash"] if v == before else v for k, v in meta.items()}
        lh.replace_artifact_file(old, "policy.json", json.dumps(meta).encode(), seed=s["seed"])
    assert main(["leaderboard", "validate", str(old)]) == 0
    ver_old = tmp_path / "v-old.json"
    assert main(["leaderboard", "verify", str(old), "--secret-file", str(secret),
                 "--hidden-sets", "2", "--out", str(ver_old)]) == rc
    again = json.loads(ver_old.read_text())["old.json"]
    assert [c["hidden_successes"] for c in again["seeds"]] == \
        [c["hidden_successes"] for c in entry["seeds"]]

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


# ---------------------------------------------------- residual PPO end to end (the toy task)
TOY_PPO = ["--set", "method.prior.demos=6", "--set", "method.prior.relative=false",
           "--set", "method.prior.bc.hidden_sizes=[32,32]", "--set", "method.prior.bc.epochs=30",
           "--set", "method.prior.bc.batch_size=64", "--set", "method.prior.bc.val_fraction=0.2",
           "--set", "method.residual_scale=[0.1]", "--set", "method.workers=0",
           "--set", "method.envs_per_worker=4", "--set", "method.num_steps_per_env=10",
           "--set", "method.hidden_dims=[32,32]", "--set", "method.checkpoint_interval_steps=40",
           "--set", "protocol.eval_episodes=3", "--set", "protocol.curve_episodes=2",
           "--set", "protocol.curve_every=2"]
"""tests/baselines/test_residual_ppo.py's end-to-end settings (its ``PPO``, ``PROTOCOL``) in
the training process."""


@pytest.fixture(scope="module")
def toy_ppo_runs(tmp_path_factory):
    """Three seeds of ``residual-ppo`` on the toy task (``toy-reach-v1`` registered for the
    module), records and saved policies under ``runs``."""
    import sys
    from pathlib import Path
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tasks"))
    import toy_reach
    mp = pytest.MonkeyPatch()
    mp.setenv("RESBENCH_CACHE", str(tmp_path_factory.mktemp("cache")))
    runs = tmp_path_factory.mktemp("ppo-runs")
    with toy_reach.toy_reach_registered():
        assert main(["run", "toy-reach", "residual-ppo", "--train-episodes", "6", "--seeds",
                     "0-2", "--out", str(runs)] + TOY_PPO) == 0
        yield runs
    mp.undo()


def test_a_residual_ppo_submission_verifies_and_a_tampered_prior_is_refused(
        toy_ppo_runs, tmp_path, standard_task, capsys):
    """``benchmark submit --policies`` copies each seed's policy with its prior/; it validates,
    and ``verify`` loads it with ``POLICY_LOADERS["residual-ppo"]`` from the seed folder: the
    public episodes replay exactly as claimed. A swapped prior file (hash restated), an extra
    file in prior/ or a prior/ symlink: exit 2."""
    import os
    import shutil
    from safetensors.numpy import save
    recs = sorted(p for p, _ in iter_records(toy_ppo_runs))
    sub = tmp_path / "board" / "ppo.json"
    assert main(["submit", str(recs[0].parent), "--method-name", "toy residual PPO",
                 "--policies", "--out", str(sub)]) == 0
    for s in range(3):
        assert sorted(os.listdir(sub.parent / f"seed-{s}" / "prior")) == \
            ["policy.json", "policy.safetensors"]
    assert main(["leaderboard", "validate", str(sub)]) == 0
    entry = verify.verify_submission(sub, SECRET, hidden_sets=2)
    assert [c["replay_mismatches"] for c in entry["seeds"]] == [0, 0, 0]
    claimed = [round(json.loads(p.read_text())["success_rate"] * 3) for p in recs]
    assert [c["claimed_successes"] for c in entry["seeds"]] == claimed
    assert all(c["hidden_episodes"] == 6 for c in entry["seeds"])
    secret = tmp_path / "secret"
    secret.write_bytes(SECRET)
    ver = tmp_path / "v.json"
    args = ["--secret-file", str(secret), "--hidden-sets", "1", "--out", str(ver)]
    rc = main(["leaderboard", "verify", str(sub)] + args)
    assert rc in (0, 1) and json.loads(ver.read_text())["ppo.json"]["seeds"][0][
        "replay_mismatches"] == 0

    def tampered(name, change):
        folder = tmp_path / name
        shutil.copytree(sub.parent, folder, symlinks=True)
        change(folder / "ppo.json", folder / "seed-1" / "prior")
        capsys.readouterr()
        assert main(["leaderboard", "verify", str(folder / "ppo.json")] + args) == 2, name
        return capsys.readouterr().err

    def swap(path, prior):
        from safetensors.numpy import load
        t = load((prior / "policy.safetensors").read_bytes())
        t["net.0.bias"] = t["net.0.bias"] + 1.0
        lh.replace_artifact_file(path, "prior/policy.safetensors", save(t), seed=1)

    def extra(path, prior):
        (prior / "notes.json").write_text("{}")

    def link(path, prior):
        shutil.move(prior, path.parent / "elsewhere")
        os.symlink(path.parent / "elsewhere", prior)

    assert "tensors_sha256 is not the SHA-256 of prior/policy.safetensors" in \
        tampered("swap", swap)
    assert "unlisted notes.json" in tampered("extra", extra)
    assert "seed-1/prior is a symbolic link" in tampered("link", link)
    assert sorted(json.loads(ver.read_text())) == ["ppo.json"]
