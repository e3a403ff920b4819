"""Building submissions from records: one configuration only, artifacts copied with their
SHA-256, atomic writes. One test runs a real (short) ``benchmark run`` end to end."""

from __future__ import annotations

import json
import os

import pytest
from safetensors.numpy import save_file

import leaderboard_helpers as lh
from helpers import synthetic_record
from resbench.leaderboard.schema import MIN_SEEDS
from resbench.leaderboard.submit import (SubmissionError, artifact_dir_of, build_submission,
                                         write_submission)
from resbench.leaderboard.validate import validate_file


def test_submission_holds_the_records_outcomes(promp_records):
    sub = build_submission(promp_records, "ProMP <b>", "prior", ["https://example.org/p"])
    assert [s.seed for s in sub.seeds] == [0, 1, 2, 3]
    assert sub.scores == [r["success_rate"] for r in promp_records]
    assert sub.task.spec_hash == promp_records[0]["spec_hash"]
    assert sub.seeds[1].episodes[1].success is True
    assert sub.seeds[1].episodes[1].seed == promp_records[1]["episodes"][1]["seed"]
    assert sub.method.name == "ProMP <b>" and not sub.has_policies
    assert sub.policy_class is None and all(s.artifact is None for s in sub.seeds)
    assert sub.versions == promp_records[0]["code"]["versions"]


def test_seed_order_of_the_records_does_not_matter(promp_records):
    a = build_submission(promp_records, "M", created=None).to_json_dict()
    b = build_submission(promp_records[::-1], "M").to_json_dict()
    a.pop("created"), b.pop("created")
    assert a == b


@pytest.mark.parametrize("change, words", [
    (dict(task="peg-insertion-v1"), "tasks"),
    (dict(method="residual-always"), "methods"),
    (dict(backend="sapien"), "engines"),
    (dict(successes=(True, False, True)), "protocols"),
    (dict(task_config={"clearance": 0.003}), "resolved specs"),
])
def test_mixed_records_are_refused(promp_records, change, words):
    kw = dict(successes=(True, False, True, False), method="promp", seed=7)
    kw.update(change)
    odd = synthetic_record(**kw)
    with pytest.raises(SubmissionError, match=words):
        build_submission(promp_records + [odd], "M")


def test_other_code_is_refused_but_another_commit_of_the_same_code_is_not(promp_records):
    odd = synthetic_record(successes=(True, False, True, False), seed=7)
    odd["code"] = dict(odd["code"], source_hash="f" * 16)
    with pytest.raises(SubmissionError, match="code identities"):
        build_submission(promp_records + [odd], "M")
    later = synthetic_record(successes=(True, False, True, False), seed=7,
                             git_commit="fedcba9876543210")
    later["created"] = "2030-01-01T00:00:00Z"
    sub = build_submission(promp_records + [later], "M")
    assert sub.code.git_commit == "fedcba9876543210" and len(sub.seeds) == 5


def test_spec_difference_is_named(promp_records):
    odd = synthetic_record(successes=(True,) * 4, seed=9, task_config={"clearance": 0.003})
    with pytest.raises(SubmissionError, match=r"task\.config\.clearance"):
        build_submission(promp_records + [odd], "M")


def test_failed_duplicate_and_too_few_seeds_are_refused(promp_records):
    failed = synthetic_record(status="failed", seed=5, successes=(True,) * 4)
    with pytest.raises(SubmissionError, match="failed run"):
        build_submission(promp_records + [failed], "M")
    with pytest.raises(SubmissionError, match=r"seed\(s\) \[1\]"):
        build_submission(promp_records + [promp_records[1]], "M")
    with pytest.raises(SubmissionError, match=f"at least {MIN_SEEDS}"):
        build_submission(promp_records[:MIN_SEEDS - 1], "M")
    with pytest.raises(SubmissionError, match="no records"):
        build_submission([], "M")


def test_bad_display_fields_are_refused_with_their_path(promp_records):
    with pytest.raises(SubmissionError, match=r"method\.links\[0\]"):
        build_submission(promp_records, "M", links=["ftp://x.org/a"])
    with pytest.raises(SubmissionError, match=r"method\.name"):
        build_submission(promp_records, "")


def test_every_seed_s_policy_is_copied_with_hashes_and_no_pickle(tmp_path, learner_records,
                                                                  checkpoint):
    out = lh.write_sub(tmp_path / "site", learner_records, policies=checkpoint)
    sub, problems = validate_file(out)
    assert problems == [] and sub.has_policies
    assert sorted(p.name for p in out.parent.iterdir()) == ["seed-0", "seed-1", "seed-2",
                                                            "seed-3", "sub.json"]
    for s in sub.seeds:
        names = sorted(f.name for f in s.artifact.files)
        assert names == ["policy.json", "policy.safetensors"]   # the policy, not the state
        folder = out.parent / f"seed-{s.seed}"
        assert sorted(p.name for p in folder.iterdir()) == names  # no replay.pkl
        for f in s.artifact.files:
            src = checkpoint[s.seed] / f.name
            assert f.sha256 == lh.sha256(src) == lh.sha256(folder / f.name)
            assert f.bytes == src.stat().st_size
        assert s.artifact.policy_class == "residual-sac"


def test_policies_come_from_every_record(learner_records, checkpoint):
    from resbench.leaderboard.submit import policies_of_records
    recs = [dict(r, extra={"checkpoint": str(checkpoint[r["cell"]["seed"]])})
            for r in learner_records]
    assert policies_of_records(recs) == checkpoint
    recs[2] = dict(recs[2], extra={})
    with pytest.raises(SubmissionError, match="the record of seed 2 names no saved policy"):
        policies_of_records(recs)


def test_policies_for_some_seeds_or_of_another_seed_are_refused(learner_records, checkpoint):
    with pytest.raises(SubmissionError, match=r"give every seed's policy \(missing \[3\]\)"):
        build_submission(learner_records, "M", policies={k: v for k, v in checkpoint.items()
                                                         if k != 3})
    with pytest.raises(SubmissionError, match="the policy of seed 0, given for seed 1"):
        build_submission(learner_records, "M", policies={**checkpoint, 1: checkpoint[0]})


def test_artifact_may_be_named_by_its_record(tmp_path, learner_records, checkpoint):
    rec = dict(learner_records[0], extra={"checkpoint": str(checkpoint[0])})
    lh_path = tmp_path / "seed0.json"
    lh_path.write_text(json.dumps(rec))
    assert artifact_dir_of(lh_path) == checkpoint[0]
    assert artifact_dir_of(checkpoint[0]) == checkpoint[0]
    with pytest.raises(SubmissionError, match="names no saved policy"):
        p = tmp_path / "promp.json"
        p.write_text(json.dumps(synthetic_record()))
        artifact_dir_of(p)


def test_artifact_of_another_configuration_or_class_is_refused(tmp_path, learner_records,
                                                                promp_records, checkpoint):
    other = lh.fake_checkpoint(tmp_path / "other", promp_records[0])     # another spec hash
    with pytest.raises(SubmissionError, match="not by these records' runs"):
        build_submission(learner_records, "M", policies={**checkpoint, 0: other})
    alien = lh.fake_checkpoint(tmp_path / "alien", learner_records[0], policy_class="pickled")
    with pytest.raises(SubmissionError, match="not registered"):
        build_submission(learner_records, "M", policies={**checkpoint, 0: alien})
    broken = lh.fake_checkpoint(tmp_path / "broken", learner_records[0])
    (broken / "policy.safetensors").write_bytes(b"\x80\x04\x95garbage pickle")
    with pytest.raises(SubmissionError, match="not a safetensors file"):
        build_submission(learner_records, "M", policies={**checkpoint, 0: broken})
    wide = lh.fake_checkpoint(tmp_path / "wide", learner_records[0])
    meta = json.loads((wide / "policy.json").read_text())
    meta["config"]["net_arch"] = [200_000, 200_000]
    (wide / "policy.json").write_text(json.dumps(meta))
    with pytest.raises(SubmissionError, match="40,000,400,000 parameters"):
        build_submission(learner_records, "M", policies={**checkpoint, 0: wide})


def test_write_refuses_to_overwrite_another_artifact(tmp_path, learner_records, checkpoint):
    folder = tmp_path / "subs"
    lh.write_sub(folder, learner_records, name="a.json", policies=checkpoint)
    lh.write_sub(folder, learner_records, name="b.json", policies=checkpoint)  # same files: ok
    save_file(lh.sac_actor_tensors(fill=1.0), str(checkpoint[1] / "policy.safetensors"))
    with pytest.raises(SubmissionError, match="its own folder"):
        lh.write_sub(folder, learner_records, name="c.json", policies=checkpoint)
    assert not (folder / "c.json").exists()


def test_write_checks_the_artifact_again(tmp_path, learner_records, checkpoint):
    sub = build_submission(learner_records, "M", policies=checkpoint)
    save_file(lh.sac_actor_tensors(fill=7.0), str(checkpoint[2] / "policy.safetensors"))
    with pytest.raises(SubmissionError, match="changed since"):
        write_submission(sub, tmp_path / "out" / "s.json", policies=checkpoint)
    assert not (tmp_path / "out" / "s.json").exists()
    assert [p for p in (tmp_path / "out").rglob("*.tmp")] == []
    with pytest.raises(SubmissionError, match="pass the checkpoint directories"):
        write_submission(sub, tmp_path / "out" / "s.json")
    with pytest.raises(SubmissionError, match=r"\.json file"):
        write_submission(sub, tmp_path / "out" / "s.txt", policies=checkpoint)


@pytest.fixture(scope="module")
def real_runs(tmp_path_factory):
    """Three seeds of a real (1-second, 3-episode) promp run."""
    from resbench.cli import main
    out = tmp_path_factory.mktemp("runs")
    rc = main(["run", "block-insertion", "promp", "--seeds", "0-2", "--out", str(out),
               "--set", "task.episode_seconds=1.0", "--set", "method.demos.n=4",
               "--set", "protocol.eval_episodes=3", "--set", "protocol.curve_episodes=1"])
    assert rc == 0
    return out


def test_real_records_make_a_valid_submission(real_runs, tmp_path):
    from resbench.results.records import iter_records
    recs = [r for _, r in iter_records(real_runs)]
    out = lh.write_sub(tmp_path, recs, method_name="ProMP (real run)")
    sub, problems = validate_file(out)
    assert problems == [], problems
    assert sub.task.id == "block-insertion-v1" and len(sub.seeds) == 3
    assert sub.spec.task.config["episode_seconds"] == 1.0
    assert sub.task.spec_hash == recs[0]["spec_hash"]
    assert sub.backend.version == recs[0]["engine"]["version"]


def test_a_package_that_is_not_installed_is_recorded_as_null(promp_records):
    recs = [dict(r, code=dict(r["code"], versions=dict(r["code"]["versions"], ray=None)))
            for r in promp_records]
    assert build_submission(recs, "M").versions["ray"] is None


def test_a_residual_ppo_policy_is_copied_with_its_prior(tmp_path):
    """``save_policy``'s layout (policy.json listing ``prior/``): the policy and the prior's two
    files are taken, not the resume state or a stray file in prior/; a prior that is a symbolic
    link, a policy.json that does not list prior/, or a prior/ link on the way out are
    refused."""
    recs = lh.records("residual-ppo", [(1, 1, 0), (0, 1, 1), (1, 0, 1)])
    ck = lh.ppo_checkpoints(tmp_path / "ck", recs)
    out = lh.write_sub(tmp_path / "site", recs, policies=ck)
    sub, problems = validate_file(out)
    assert problems == [] and sub.policy_class == "residual-ppo"
    for s in sub.seeds:
        folder = out.parent / f"seed-{s.seed}"
        assert lh.listing(folder) == sorted(
            [("prior", -1)] + [(f.name, f.bytes) for f in s.artifact.files])
        for f in s.artifact.files:
            assert f.sha256 == lh.sha256(ck[s.seed] / f.name) == lh.sha256(folder / f.name)
    # a prior that is a link to another folder
    bad = lh.fake_ppo_checkpoint(tmp_path / "bad", recs[0])
    os.rename(bad / "prior", tmp_path / "real-prior")
    os.symlink(tmp_path / "real-prior", bad / "prior")
    with pytest.raises(SubmissionError, match="prior/ is not a folder"):
        build_submission(recs, "M", policies={**ck, 0: bad})
    meta = json.loads((ck[1] / "policy.json").read_text())
    (ck[1] / "policy.json").write_text(json.dumps({**meta, "files": ["policy.safetensors"]}))
    with pytest.raises(SubmissionError, match="lists its prior folder"):
        build_submission(recs, "M", policies=ck)
    (ck[1] / "policy.json").write_text(json.dumps(meta))
    other = tmp_path / "other"
    (other / "seed-0").mkdir(parents=True)
    os.symlink(tmp_path, other / "seed-0" / "prior")
    with pytest.raises(SubmissionError, match="prior exists and is not a folder"):
        write_submission(build_submission(recs, "M", policies=ck), other / "sub.json", ck)
    assert not (tmp_path / "policy.json").exists()
