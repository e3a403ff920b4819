"""The submission models: round trip, bounds, consistency checks with their JSON paths, and the
committed JSON Schema."""

from __future__ import annotations

import copy
import json
import re

import pytest
from pydantic import ValidationError

from resbench.leaderboard import schema
from resbench.leaderboard.problems import error_problems, json_path
from resbench.leaderboard.schema import MIN_SEEDS, Submission, export_schema, spec_hash
from resbench.leaderboard.submit import build_submission


@pytest.fixture
def good(promp_records) -> dict:
    return build_submission(promp_records, "ProMP", "the nominal prior",
                            ["https://example.org/paper"]).to_json_dict()


def problems(data: dict) -> list[tuple[str, str]]:
    with pytest.raises(ValidationError) as e:
        Submission.model_validate(data)
    return error_problems(e.value)


def paths(data: dict) -> set[str]:
    return {p for p, _ in problems(data)}


def test_round_trip_through_json(good):
    sub = Submission.model_validate(json.loads(json.dumps(good)))
    assert sub.to_json_dict() == good
    assert good["seeds"][0]["episodes"][0].keys() == {"seed", "success", "return", "length"}
    assert sub.scores == [0.25, 0.5, 0.5, 0.75]
    # The spec hash is the records' own: the spec is stored unchanged.
    assert spec_hash(sub.spec) == good["task"]["spec_hash"]


def test_committed_json_schema_matches_the_models(tmp_path):
    fresh = export_schema(tmp_path / "s.json")
    assert fresh.read_text() == schema.SCHEMA_PATH.read_text(), (
        "leaderboard/submission.schema.json is stale: regenerate it with "
        "`.venv/bin/python -m resbench.leaderboard.schema`")
    assert json.loads(schema.SCHEMA_PATH.read_text()) == Submission.model_json_schema()


def test_task_id_pattern_is_the_registry_s():
    from resbench.tasks import registry
    from resbench.tasks.registry import TASK_ID_RE
    ours = re.compile(schema.TASK_ID_PATTERN)
    for tid in list(registry) + ["a-v1", "peg-in-hole-v12", "A-v1", "a-v", "a--b-v1", "-a-v1",
                                 "a-b-v01x", "a_b-v1", "a-b-c-v3"]:
        assert bool(ours.match(tid)) == bool(TASK_ID_RE.match(tid)), tid


@pytest.mark.parametrize("where, value", [
    (("seeds", 1, "episodes", 2, "success"), "yes"),
    (("seeds", 1, "episodes", 2, "success"), 1),
    (("seeds", 0, "seed"), 1.0),
    (("seeds", 0, "episodes", 0, "return"), "1.0"),
    (("seeds", 0, "episodes", 0, "return"), 1e16),
    (("seeds", 0, "episodes", 0, "length"), -1),
    (("seeds", 2, "curve", 0, "success_rate"), 1.5),
    (("method", "name"), ""),
    (("method", "name"), "x" * 81),
    (("method", "name"), "bell\x07"),
    (("method", "name"), "evil\u202eoverride"),
    (("method", "description"), "d" * 1001),
    (("method", "links", 0), "javascript:alert(1)"),
    (("method", "links", 0), "file:///etc/passwd"),
    (("method", "links", 0), "https://exa mple.org"),
    (("created",), "2024-01-01T00:00:00"),
    (("code", "git_commit"), "not-hex"),
    (("backend", "version"), "1.0 beta"),
])
def test_bad_values_are_refused_at_their_path(good, where, value):
    d = copy.deepcopy(good)
    node = d
    for k in where[:-1]:
        node = node[k]
    node[where[-1]] = value
    assert json_path(where) in paths(d)


def test_paths_look_like_json_paths():
    assert json_path(("seeds", 2, "episodes", 4, "success")) == "seeds[2].episodes[4].success"
    assert json_path(()) == "$"
    assert json_path(("versions", "a b")) == 'versions["a b"]'


@pytest.mark.parametrize("where", [(), ("task",), ("seeds", 0), ("seeds", 0, "episodes", 0),
                                   ("seeds", 0, "curve", 0), ("spec",), ("spec", "protocol"),
                                   ("method",), ("code",), ("backend",), ("protocol",)])
def test_unknown_fields_are_refused_everywhere(good, where):
    d = copy.deepcopy(good)
    node = d
    for k in where:
        node = node[k]
    node["surprise"] = 1
    assert json_path(where + ("surprise",)) in paths(d)


def test_bounds_on_sizes(good):
    d = copy.deepcopy(good)
    d["seeds"] = d["seeds"][:MIN_SEEDS - 1]
    assert "seeds" in paths(d)
    d = copy.deepcopy(good)
    d["method"]["links"] = ["https://example.org/"] * 11
    assert "method.links" in paths(d)
    d = copy.deepcopy(good)
    d["versions"] = {f"p{i}": "1" for i in range(101)}
    assert "versions" in paths(d)
    d = copy.deepcopy(good)
    deep: list = [1]
    for _ in range(20):
        deep = [deep]
    d["spec"]["task"]["config"]["deep"] = deep
    assert "spec.task.config" in paths(d)


def test_episode_seeds_must_be_the_protocol_s_evaluation_set(good):
    d = copy.deepcopy(good)
    d["seeds"][2]["episodes"][3]["seed"] += 1
    msgs = dict(problems(d))
    assert "is not episode 3 of the evaluation set of seed 2" in msgs["seeds[2].episodes[3].seed"]
    d = copy.deepcopy(good)
    d["seeds"][1]["episodes"].pop()
    d["seeds"][1]["curve"][-1]["eval_episodes"] = 3
    d["seeds"][1]["success_rate"] = 1 / 3
    d["seeds"][1]["curve"][-1]["success_rate"] = 1 / 3
    assert "seeds[1].episodes" in paths(d)


def test_seeds_are_unique_and_rates_follow_from_episodes(good):
    d = copy.deepcopy(good)
    d["seeds"][3] = copy.deepcopy(d["seeds"][0])
    assert "seeds[3].seed" in paths(d)
    d = copy.deepcopy(good)
    d["seeds"][0]["episodes"][1]["success"] = True        # 2 of 4 now, 0.25 claimed
    assert "seeds[0].success_rate" in paths(d)
    d = copy.deepcopy(good)
    d["seeds"][0]["curve"][-1]["success_rate"] = 1.0
    assert "seeds[0].curve[0]" in paths(d)


def test_spec_and_summary_must_agree(good):
    d = copy.deepcopy(good)
    d["task"]["spec_hash"] = "0" * 12
    assert "task.spec_hash" in paths(d)
    d = copy.deepcopy(good)
    d["spec"]["task"]["config"]["clearance"] = 0.5            # an edited spec
    assert "task.spec_hash" in paths(d)
    d = copy.deepcopy(good)
    d["backend"]["name"] = "sapien"
    assert "backend.name" in paths(d)
    d = copy.deepcopy(good)
    d["protocol"]["eval_episodes"] = 5
    assert "protocol.eval_episodes" in paths(d)
    d = copy.deepcopy(good)
    d["protocol"]["name"] = d["spec"]["protocol"]["name"] = "resbench-eval/9"
    assert "protocol.name" in paths(d)


ART = {"policy_class": "residual-sac",
       "files": [{"name": "policy.json", "sha256": "0" * 64, "bytes": 1},
                 {"name": "policy.safetensors", "sha256": "1" * 64, "bytes": 1}]}


def _with_art(good: dict, art: dict, seeds=None) -> dict:
    d = copy.deepcopy(good)
    for k, s in enumerate(d["seeds"]):
        if seeds is None or k in seeds:
            s["artifact"] = copy.deepcopy(art)
    return d


def test_artifact_file_names_are_plain(good):
    Submission.model_validate(_with_art(good, ART))
    for bad in ["../x.json", "/etc/passwd", "a/b.json", ".hidden.json", "a..json", "x.pkl",
                "x\\y.json", "x.json\x00", "p\u00f6licy.json", "x" * 100 + ".json", "",
                "C:x.json"]:
        a = copy.deepcopy(ART)
        a["files"][1]["name"] = bad
        d = _with_art(good, ART)
        d["seeds"][1]["artifact"] = a
        assert "seeds[1].artifact.files[1].name" in paths(d), bad
    a = copy.deepcopy(ART)
    a["files"] = a["files"][1:]
    assert "seeds[0].artifact" in paths(_with_art(good, a))            # no policy.json
    a = copy.deepcopy(ART)
    a["files"][1]["bytes"] = schema.MAX_WEIGHTS_BYTES + 1
    assert "seeds[0].artifact.files[1].bytes" in paths(_with_art(good, a))


def test_every_seed_or_none_carries_a_policy_of_one_class(good):
    msgs = dict(problems(_with_art(good, ART, {0, 2})))
    assert msgs["seeds"] == ("seeds [0, 2] carry a policy and seeds [1, 3] do not: give every "
                             "seed's policy (verify re-measures each) or none")
    d = _with_art(good, ART)
    d["seeds"][3]["artifact"]["policy_class"] = "bc"
    assert "2 classes (bc, residual-sac)" in dict(problems(d))["seeds"]


def test_format_1_is_refused_with_what_to_do(good):
    d = copy.deepcopy(good)
    d["schema_version"] = "resbench.submission/1"
    msg = dict(problems(d))["schema_version"]
    assert "benchmark submit RUNS --policies" in msg and "one seed's policy" in msg


def test_exported_schema_checks_submissions_outside_python(good):
    """The committed schema is usable by any JSON Schema validator (here ``jsonschema``)."""
    jsonschema = pytest.importorskip("jsonschema")
    s = json.loads(schema.SCHEMA_PATH.read_text())
    jsonschema.Draft202012Validator.check_schema(s)
    v = jsonschema.Draft202012Validator(s)
    assert list(v.iter_errors(good)) == []
    bad = copy.deepcopy(good)
    bad["seeds"][0]["episodes"][0]["surprise"] = 1
    bad["seeds"][1]["artifact"] = {"policy_class": "x", "files": [
        {"name": "../p.json", "sha256": "0" * 64, "bytes": 1}]}
    bad["spec"]["surprise"] = 1
    assert {tuple(e.absolute_path)[:3] for e in v.iter_errors(bad)} == {
        ("seeds", 0, "episodes"), ("seeds", 1, "artifact"), ("spec",)}
