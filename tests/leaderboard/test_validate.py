"""``validate_file``: hostile files are refused with JSON paths, never with an exception."""

from __future__ import annotations

import hashlib
import json
import os
import pickle

import pytest

import leaderboard_helpers as lh
from resbench.leaderboard import validate as v
from resbench.leaderboard.validate import nesting_depth, validate_file


@pytest.fixture
def with_artifact(tmp_path, learner_records, checkpoint):
    """A valid submission with an artifact: (path, its JSON data)."""
    path = lh.write_sub(tmp_path / "sub", learner_records, policies=checkpoint)
    return path, json.loads(path.read_text())


def rewrite(path, data) -> None:
    path.write_text(json.dumps(data))


def only_paths(path) -> set[str]:
    sub, problems = validate_file(path)
    assert sub is None and problems
    assert all(isinstance(p, str) and isinstance(m, str) and m for p, m in problems)
    return {p for p, _ in problems}


def test_valid_file_validates(with_artifact):
    sub, problems = validate_file(with_artifact[0])
    assert problems == [] and sub.has_policies and sub.policy_class == "residual-sac"


@pytest.mark.parametrize("text, words", [
    ('{"a": NaN}', "NaN is not a JSON number"),
    ('{"a": -Infinity}', "-Infinity is not a JSON number"),
    ('{"a": 1e999}', "overflows to infinity"),
    ('{"a": ' + "9" * 30 + "}", "integer literal of 30 digits"),
    ('{"a": 1, "b": {"c": 1, "c": 2}}', 'duplicate key "c"'),
    ('{"a": [1, 2', "invalid JSON at line 1"),
    ("", "invalid JSON"),
    ('"\\udc00"', "not valid Unicode"),
    ('{"\\ud800": 1}', "not valid Unicode"),
    ("[" * 25 + "]" * 25, "nested 25 deep"),
    ("[" * 100_000, "nested 100000 deep"),
])
def test_json_reading_refusals(tmp_path, text, words):
    p = tmp_path / "s.json"
    p.write_text(text)
    sub, problems = validate_file(p)
    assert sub is None and problems[0][0] == "$" and words in problems[0][1], problems


def test_depth_ignores_brackets_inside_strings():
    assert nesting_depth('{"a": "[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[["}') == 1
    assert nesting_depth('{"a": "\\"[[[[", "b": [[]]}') == 3
    assert nesting_depth("") == 0


def test_file_level_refusals(tmp_path, monkeypatch, with_artifact):
    p = tmp_path / "b.json"
    p.write_bytes(b'{"schema_version": "\xff\xfe"}')
    assert "not UTF-8" in validate_file(p)[1][0][1]
    assert "no such file" in validate_file(tmp_path / "none.json")[1][0][1]
    assert "not a regular file" in validate_file(tmp_path)[1][0][1]
    monkeypatch.setattr(v, "MAX_SUBMISSION_BYTES", 100)
    assert "at most 100 are read" in validate_file(with_artifact[0])[1][0][1]


def test_every_model_error_is_listed_with_its_path(with_artifact):
    path, data = with_artifact
    data["seeds"][2]["episodes"][3]["success"] = "yes"
    data["seeds"][0]["episodes"][1]["return"] = None
    data["method"]["links"] = ["javascript:alert(1)"]
    data["extra_field"] = {}
    rewrite(path, data)
    assert only_paths(path) == {"seeds[2].episodes[3].success", "seeds[0].episodes[1].return",
                                "method.links[0]", "extra_field"}


def test_problems_are_capped(monkeypatch, with_artifact):
    monkeypatch.setattr(v, "MAX_PROBLEMS", 50)
    path, data = with_artifact
    for s in data["seeds"]:
        for e in s["episodes"]:
            e["success"] = "no"
            e["length"] = -1
    data["versions"] = {f"bad key {i}": "1" for i in range(100)}
    rewrite(path, data)
    problems = validate_file(path)[1]
    assert len(problems) == 51 and problems[-1] == ("$", "82 more problems not listed")


def test_root_that_is_not_an_object(tmp_path):
    for text in ("[]", "null", "1", '"x"'):
        p = tmp_path / "r.json"
        p.write_text(text)
        assert only_paths(p) == {"$"}


def test_missing_artifact_file(with_artifact):
    path, _ = with_artifact
    (path.parent / "seed-0" / "policy.safetensors").unlink()
    assert only_paths(path) == {"seeds[0].artifact"}
    sub, problems = validate_file(path)
    assert "seed-0/ must hold exactly the files listed (missing policy.safetensors)" in \
        problems[0][1]


def test_seed_folder_must_be_a_plain_folder_of_exactly_the_listed_files(tmp_path, with_artifact):
    path, _ = with_artifact
    (path.parent / "seed-1" / "replay.pkl").write_bytes(b"\x80\x04N.")
    sub, problems = validate_file(path)
    assert sub is None and problems == [("seeds[1].artifact", "seed-1/ must hold exactly the "
                                         "files listed (unlisted replay.pkl)")]
    (path.parent / "seed-1" / "replay.pkl").unlink()
    os.replace(path.parent / "seed-2", tmp_path / "elsewhere")
    os.symlink(tmp_path / "elsewhere", path.parent / "seed-2")
    sub, problems = validate_file(path)
    assert sub is None and problems[0][0] == "seeds[2].artifact"
    assert "symbolic link or not a folder" in problems[0][1]


def test_one_policy_filed_as_two_seeds_is_refused(with_artifact):
    path, data = with_artifact
    for name in ("policy.safetensors",):
        raw = (path.parent / "seed-0" / name).read_bytes()
        lh.replace_artifact_file(path, name, raw, seed=1)
    sub, problems = validate_file(path)
    assert sub is None and problems == [("seeds[1].artifact.files", "seed 1's weights are seed "
                                         "0's (the same file): each seed's claim is its own "
                                         "run's policy")]


def test_a_policy_filed_under_another_seed_is_refused(with_artifact):
    path, _ = with_artifact
    meta = json.loads((path.parent / "seed-1" / "policy.json").read_text())
    meta["seed"] = 0
    lh.replace_artifact_file(path, "policy.json", json.dumps(meta).encode(), seed=1)
    msgs = dict(validate_file(path)[1])
    assert msgs["seeds[1].artifact.files[0].name"] == ("policy.json is the policy of seed 0, "
                                                       "filed as seed 1's")


def test_artifact_symlink_is_refused_even_to_an_identical_file(tmp_path, with_artifact):
    path, _ = with_artifact
    target = tmp_path / "elsewhere.safetensors"
    os.replace(path.parent / "seed-0" / "policy.safetensors", target)
    os.symlink(target, path.parent / "seed-0" / "policy.safetensors")
    sub, problems = validate_file(path)
    assert sub is None and "symbolic link" in problems[0][1]


def test_artifact_hash_and_size_must_match(with_artifact):
    path, data = with_artifact
    weights = path.parent / "seed-0" / "policy.safetensors"
    raw = bytearray(weights.read_bytes())
    raw[-1] ^= 1
    weights.write_bytes(bytes(raw))
    assert only_paths(path) == {"seeds[0].artifact.files[1].sha256"}
    weights.write_bytes(bytes(raw) + b"x")
    assert only_paths(path) == {"seeds[0].artifact.files[1].bytes"}


def test_a_pickle_is_not_safetensors(with_artifact):
    path, data = with_artifact
    evil = pickle.dumps({"w": [1.0, 2.0]}) + b"cos\nsystem\n(S'echo never run'\ntR."
    weights = path.parent / "seed-0" / "policy.safetensors"
    weights.write_bytes(evil)
    f = data["seeds"][0]["artifact"]["files"][1]
    f["sha256"], f["bytes"] = hashlib.sha256(evil).hexdigest(), len(evil)
    rewrite(path, data)
    sub, problems = validate_file(path)
    assert sub is None and problems[0][0] == "seeds[0].artifact.files[1].name"
    assert "not a safetensors file" in problems[0][1]


def test_policy_class_must_be_registered_and_agree(with_artifact):
    path, data = with_artifact
    for s in data["seeds"]:
        s["artifact"]["policy_class"] = "pickle-loader"
    rewrite(path, data)
    msgs = dict(validate_file(path)[1])
    assert "not a registered policy class" in msgs["seeds[2].artifact.policy_class"]
    for s in data["seeds"]:
        s["artifact"]["policy_class"] = "bc"
    rewrite(path, data)
    msgs = dict(validate_file(path)[1])
    assert "policy.json names policy class 'residual-sac', the artifact's policy_class is " \
           "'bc'" in msgs["seeds[0].artifact.files[0].name"]
    data["seeds"][0]["artifact"]["policy_class"] = "residual-sac"
    rewrite(path, data)
    assert "the seeds' policies are of 2 classes" in dict(validate_file(path)[1])["seeds"]


def test_policies_for_some_seeds_only_are_refused(with_artifact):
    path, data = with_artifact
    data["seeds"][1]["artifact"] = None
    rewrite(path, data)
    msgs = dict(validate_file(path)[1])
    assert msgs["seeds"].startswith("seeds [0, 2, 3] carry a policy and seeds [1] do not")


def test_json_artifact_files_are_read_as_hostile_json(with_artifact):
    path, data = with_artifact
    side = path.parent / "seed-0" / "policy.json"
    side.write_text('{"a": NaN}')
    f = data["seeds"][0]["artifact"]["files"][0]
    f["sha256"], f["bytes"] = lh.sha256(side), side.stat().st_size
    rewrite(path, data)
    sub, problems = validate_file(path)
    assert sub is None and "NaN" in problems[0][1]
    assert problems[0][0] == "seeds[0].artifact.files[0].name"


# ------------------------------------------------------------- residual PPO: prior/ sub-folder
@pytest.fixture
def ppo_sub(tmp_path):
    """A valid submission of residual-PPO policies, each with its BC prior in prior/."""
    recs = lh.records("residual-ppo", [(1, 1, 0), (0, 1, 1), (1, 0, 1)])
    return lh.write_sub(tmp_path / "ppo", recs, policies=lh.ppo_checkpoints(tmp_path / "ppo-ck",
                                                                            recs))


def _one(path) -> str:
    sub, problems = validate_file(path)
    assert sub is None and len(problems) == 1, problems
    return problems[0][1]


def test_a_residual_ppo_policy_carries_its_prior(ppo_sub):
    sub, problems = validate_file(ppo_sub)
    assert problems == [] and sub.policy_class == "residual-ppo"
    names = [f.name for f in sub.seeds[0].artifact.files]
    assert names == ["policy.json", "policy.safetensors", "prior/policy.json",
                     "prior/policy.safetensors"]
    assert sorted(os.listdir(ppo_sub.parent / "seed-0" / "prior")) == names[:2]   # no stray file


def test_the_prior_folder_is_exactly_its_two_plain_files(ppo_sub, tmp_path):
    prior = ppo_sub.parent / "seed-0" / "prior"
    (prior / "extra.json").write_text("{}")
    assert "seed-0/prior/ must hold exactly the files listed (unlisted extra.json)" in _one(ppo_sub)
    (prior / "extra.json").unlink()
    os.rename(prior, tmp_path / "elsewhere")
    os.symlink(tmp_path / "elsewhere", prior)
    assert "seed-0/prior is a symbolic link or not a folder" in _one(ppo_sub)
    os.unlink(prior)
    os.mkdir(prior)
    for n in ("policy.json", "policy.safetensors"):
        os.symlink(tmp_path / "elsewhere" / n, prior / n)
    sub, problems = validate_file(ppo_sub)
    assert sub is None and all("symbolic link" in m for _, m in problems) and len(problems) == 2


def test_a_swapped_prior_is_refused(ppo_sub, tmp_path):
    """Another prior's weights (hash and size restated in the submission): its policy.json's
    tensors_sha256 no longer names them (load_bc would refuse it); another shape: refused by the
    architecture."""
    from safetensors.numpy import save
    lh.replace_artifact_file(ppo_sub, "prior/policy.safetensors",
                             save(lh.bc_tensors(fill=0.5)))
    assert _one(ppo_sub) == ("prior/policy.json's tensors_sha256 is not the SHA-256 of "
                             "prior/policy.safetensors (its loader refuses it)")
    lh.replace_artifact_file(ppo_sub, "prior/policy.safetensors",
                             save(lh.bc_tensors(hidden=[9])))
    assert "the prior's weights' net.0.bias has shape [9], the network prior/policy.json " \
        "describes (obs_dim 4, hidden_sizes [6], act_dim 2) needs [6]" in _one(ppo_sub)


def test_prior_names_are_only_residual_ppo_s_and_only_those_two(ppo_sub, with_artifact):
    data = json.loads(ppo_sub.read_text())
    for bad in ("prior/other.json", "prior/../policy.json", "prior/prior/policy.json",
                "/prior/policy.json", "prior\\policy.json", "prior//policy.json"):
        d = json.loads(json.dumps(data))
        d["seeds"][0]["artifact"]["files"][2]["name"] = bad
        rewrite(ppo_sub, d)
        assert "seeds[0].artifact.files[2].name" in only_paths(ppo_sub), bad
    d = json.loads(json.dumps(data))
    del d["seeds"][0]["artifact"]["files"][3]
    rewrite(ppo_sub, d)
    assert "holds its BC prior" in _one(ppo_sub)
    path, sac = with_artifact
    sac["seeds"][0]["artifact"]["files"].append(dict(sac["seeds"][0]["artifact"]["files"][0],
                                                     name="prior/policy.json"))
    rewrite(path, sac)
    assert "only a residual-PPO policy's artifact holds a prior/ folder" in _one(path)
