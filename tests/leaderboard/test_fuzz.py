"""Hostile submissions generated with hypothesis: every one is refused with problems (never an
exception), the validate command exits 2 listing them, and nothing is written anywhere.

Each example starts from a valid submission with an artifact and applies one hostile change of a
kind in ``KINDS``; every kind yields an invalid file by construction (e.g. a changed leaf takes a
value of another JSON type, which the strict models or the spec hash refuse). The test counts the
examples it ran and requires at least ``MIN_EXAMPLES``, each kind at least a few times.
"""

from __future__ import annotations

import contextlib
import copy
import hashlib
import io
import json
import os
import pickle
import shutil
import string
import struct
import tempfile
from collections import Counter
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import leaderboard_helpers as lh
from resbench.args import OneLineParser
from resbench.leaderboard.board import build_board
from resbench.leaderboard.cli import add_leaderboard_parsers
from resbench.leaderboard.validate import validate_file

MIN_EXAMPLES = 350
EXAMPLES = 400
KINDS = ("type", "nonfinite", "huge_number", "huge_string", "deep", "duplicate_key", "unknown",
         "hash", "traversal", "symlink", "pickle", "truncated", "bytes", "consistency", "root",
         "wide", "mismatch", "prior_folder", "prior_swap", "prior_name")
PRIOR_KINDS = ("prior_folder", "prior_swap", "prior_name")
"""Changes to a residual-PPO submission's ``prior/`` (its BC prior, the one sub-folder an
artifact may hold): its listing and links, its files' contents, its names."""
PPO_FILES = ("policy.json", "policy.safetensors", "prior/policy.json", "prior/policy.safetensors")


@pytest.fixture(scope="module", autouse=True)
def _hypothesis_home(tmp_path_factory):
    """Hypothesis keeps its caches in a temp folder, not in the working directory."""
    from hypothesis.configuration import set_hypothesis_home_dir
    set_hypothesis_home_dir(tmp_path_factory.mktemp("hypothesis-home"))
    yield
    set_hypothesis_home_dir(None)


@pytest.fixture(scope="module")
def base(tmp_path_factory) -> tuple[Path, dict, list[tuple]]:
    """(folder with a valid submission + artifact, its JSON, its leaf paths)."""
    folder = tmp_path_factory.mktemp("fuzz-base")
    recs = lh.records("residual-always", [(1, 1, 0), (0, 1, 1), (1, 1, 1)])
    ckpts = lh.checkpoints(folder / "ckpt", recs)
    path = lh.write_sub(folder / "sub", recs, policies=ckpts, method_name="Base",
                        links=["https://example.org/x"])
    assert validate_file(path)[1] == []
    data = json.loads(path.read_text())
    return path.parent, data, _leaves(data)


@pytest.fixture(scope="module")
def ppo_base(tmp_path_factory) -> tuple[Path, dict]:
    """(folder with a valid residual-PPO submission, each seed's prior in prior/, its JSON)."""
    folder = tmp_path_factory.mktemp("fuzz-ppo")
    recs = lh.records("residual-ppo", [(1, 1, 0), (0, 1, 1), (1, 1, 1)])
    path = lh.write_sub(folder / "sub", recs, policies=lh.ppo_checkpoints(folder / "ckpt", recs))
    assert validate_file(path)[1] == []
    return path.parent, json.loads(path.read_text())


@st.composite
def hostile_prior(draw, ppo_base, kind):
    """``(kind, files)`` of a residual-PPO submission whose seed 0's prior/ is changed."""
    folder, data = ppo_base
    d = copy.deepcopy(data)
    files: dict[str, object] = {f"seed-{s}/{n}": (folder / f"seed-{s}" / n).read_bytes()
                                for s in range(3) for n in PPO_FILES}
    art = d["seeds"][0]["artifact"]
    if kind == "prior_folder":
        what = draw(st.sampled_from(["extra", "dir_link", "file_link", "missing", "nested"]))
        if what == "extra":
            files[f"seed-0/prior/{draw(st.sampled_from(['x.json', 'policy.pkl', '.hidden']))}"] \
                = b"{}"
        elif what == "dir_link":
            target = draw(st.sampled_from(["../seed-1/prior", str(folder / "seed-0" / "prior"),
                                           "/etc", "."]))
            files = {k: v for k, v in files.items() if not k.startswith("seed-0/prior/")}
            files["seed-0/prior"] = ("symlink", target)
        elif what == "file_link":
            n = draw(st.sampled_from(["policy.json", "policy.safetensors"]))
            files[f"seed-0/prior/{n}"] = ("symlink", str(folder / "seed-0" / "prior" / n))
        elif what == "missing":
            n = draw(st.sampled_from(["policy.json", "policy.safetensors"]))
            del files[f"seed-0/prior/{n}"]
        else:
            files["seed-0/prior/prior/policy.json"] = files["seed-0/prior/policy.json"]
    elif kind == "prior_swap":
        # the prior's files changed, the submission's hashes and sizes restated (as a cheater
        # can): other values, another shape, another class or dims in its policy.json
        from safetensors.numpy import load, save
        what = draw(st.sampled_from(["values", "shape", "class", "hidden", "dims", "pickle"]))
        if what == "values":
            t = load(files["seed-0/prior/policy.safetensors"])
            t["net.0.bias"] = t["net.0.bias"] + draw(st.floats(0.1, 10.0))
            files["seed-0/prior/policy.safetensors"] = save(t)
        elif what == "shape":
            files["seed-0/prior/policy.safetensors"] = save(lh.bc_tensors(hidden=draw(
                st.lists(st.integers(1, 12), min_size=1, max_size=3)
                .filter(lambda h: h != lh.PRIOR_HIDDEN))))
        elif what == "pickle":
            files["seed-0/prior/policy.safetensors"] = pickle.dumps({"w": [1.0]})
        else:
            meta = json.loads(files["seed-0/prior/policy.json"])
            if what == "class":
                meta["policy_class"] = draw(st.sampled_from(["residual-ppo", "residual-sac",
                                                             None, 1]))
            elif what == "hidden":
                meta["config"]["hidden_sizes"] = draw(st.sampled_from(
                    [[200_000, 200_000], [7], [6, 6], [10 ** 9]]))
            else:
                meta[draw(st.sampled_from(["obs_dim", "act_dim"]))] = draw(st.sampled_from(
                    [0, 3, 5, 10 ** 9, True, "4"]))
            files["seed-0/prior/policy.json"] = json.dumps(meta).encode()
        for f in art["files"]:
            f["sha256"] = hashlib.sha256(files[f"seed-0/{f['name']}"]).hexdigest()
            f["bytes"] = len(files[f"seed-0/{f['name']}"])
    else:
        i = draw(st.sampled_from([2, 3]))
        what = draw(st.sampled_from(["name", "drop", "class"]))
        if what == "name":
            art["files"][i]["name"] = draw(st.sampled_from([
                "prior/other.json", "prior/../policy.json", "prior//policy.json",
                "/prior/policy.json", "prior/prior/policy.json", "Prior/policy.json",
                "prior\\policy.json", "./prior/policy.json", "prior/", "prior"]))
        elif what == "drop":
            del art["files"][i]
        else:                    # a prior/ in a class that has none
            for a in (s["artifact"] for s in d["seeds"]):
                a["policy_class"] = "residual-sac"
    files["sub.json"] = json.dumps(d).encode()
    return kind, files


def _leaves(x, loc=()) -> list[tuple]:
    if isinstance(x, dict):
        return [p for k, v in x.items() for p in _leaves(v, loc + (k,))] or [loc]
    if isinstance(x, list):
        return [p for i, v in enumerate(x) for p in _leaves(v, loc + (i,))] or [loc]
    return [loc]


def _get(d, loc):
    for k in loc:
        d = d[k]
    return d


def _set(d, loc, value):
    _get(d, loc[:-1])[loc[-1]] = value


def _dumps_dup(x, target: tuple, loc=()) -> str:
    """JSON text of ``x`` in which the object at ``target`` lists its first key twice."""
    if isinstance(x, dict):
        items = [f"{json.dumps(k)}: {_dumps_dup(v, target, loc + (k,))}" for k, v in x.items()]
        if loc == target and items:
            items.insert(0, items[0])
        return "{" + ", ".join(items) + "}"
    if isinstance(x, list):
        return "[" + ", ".join(_dumps_dup(v, target, loc + (i,)) for i, v in enumerate(x)) + "]"
    return json.dumps(x)


def _objects(x, loc=()) -> list[tuple]:
    """Paths of non-empty objects in ``x``."""
    out = [loc] if isinstance(x, dict) and x else []
    items = x.items() if isinstance(x, dict) else enumerate(x) if isinstance(x, list) else []
    for k, v in items:
        out.extend(_objects(v, loc + (k,)))
    return out


_JSON_TYPES = {"str": str, "int": int, "float": float, "bool": bool, "list": list, "dict": dict,
               "none": type(None)}


def _kind_of(v) -> str:
    return next(n for n, t in _JSON_TYPES.items() if type(v) is t)


_VALUES = {
    "str": st.text(max_size=20), "int": st.integers(-10 ** 18, 10 ** 18),
    "float": st.floats(allow_nan=False, allow_infinity=False), "bool": st.booleans(),
    "none": st.none(), "list": st.lists(st.integers(), max_size=3),
    "dict": st.dictionaries(st.text(max_size=5), st.integers(), max_size=3),
}


@st.composite
def hostile(draw, base, ppo_base):
    """``(kind, files)``: files to write into an empty folder (name -> bytes, or
    ``("symlink", target)``), the submission being ``sub.json``."""
    folder, data, leaves = base
    d = copy.deepcopy(data)
    files: dict[str, object] = {f"seed-{s}/{n}": (folder / f"seed-{s}" / n).read_bytes()
                                for s in range(3) for n in ("policy.json", "policy.safetensors")}
    art = d["seeds"][0]["artifact"]             # the hostile changes go to seed 0's policy
    arts = [s["artifact"] for s in data["seeds"]]
    kind = draw(st.sampled_from(KINDS))
    if kind in PRIOR_KINDS:
        return draw(hostile_prior(ppo_base, kind))
    text = None
    if kind == "type":
        loc = draw(st.sampled_from([p for p in leaves if _get(d, p) is not None]))
        old = _kind_of(_get(d, loc))
        # Another JSON type than the original; an int is a valid float, so not for floats.
        others = [k for k in _VALUES if k != old and not (old == "float" and k == "int")
                  and not (k == "none" and (loc == ("code", "git_commit")
                                            or loc[0] == "versions"))]   # null is allowed
        _set(d, loc, draw(_VALUES[draw(st.sampled_from(others))]))
    elif kind == "nonfinite":
        loc = draw(st.sampled_from([p for p in leaves if _kind_of(_get(d, p)) in ("int", "float")]))
        _set(d, loc, "@@TOKEN@@")
        token = draw(st.sampled_from(["NaN", "Infinity", "-Infinity", "1e400", "-1e999",
                                      "1" + "0" * 400 + ".0"]))
        text = json.dumps(d).replace('"@@TOKEN@@"', token)
    elif kind == "huge_number":
        loc = draw(st.sampled_from([p for p in leaves if _kind_of(_get(d, p)) in ("int", "float")]))
        _set(d, loc, "@@TOKEN@@")
        token = draw(st.sampled_from(["1e300", "-1e300", "9" * 25, "-" + "9" * 25,
                                      "1" + "0" * 5000, "18446744073709551616"]))
        text = json.dumps(d).replace('"@@TOKEN@@"', token)
    elif kind == "huge_string":
        loc = draw(st.sampled_from([p for p in leaves if isinstance(_get(d, p), str)]))
        size = draw(st.sampled_from([1_001, 100_000, 3_000_000]))
        _set(d, loc, draw(st.sampled_from(string.ascii_letters)) * size)
    elif kind == "deep":
        loc = draw(st.sampled_from(leaves))
        depth = draw(st.integers(25, 3000))
        opener = draw(st.sampled_from(["[", '{"k": ']))
        closer = "]" if opener == "[" else "}"
        _set(d, loc, "@@TOKEN@@")
        text = json.dumps(d).replace('"@@TOKEN@@"', opener * depth + "1" + closer * depth)
    elif kind == "duplicate_key":
        text = _dumps_dup(d, draw(st.sampled_from(_objects(d))))
    elif kind == "unknown":
        # Objects of the models (not inside free-form spec parts, where the spec hash refuses).
        loc = draw(st.sampled_from([p for p in _objects(d)]))
        key = draw(st.text(min_size=1, max_size=12))
        obj = _get(d, loc)
        if key in obj:
            key = key + "_extra"
        obj[key] = draw(_VALUES["int"])
    elif kind == "hash":
        where = draw(st.sampled_from(["spec_hash", "sha256", "spec"]))
        if where == "spec_hash":
            d["task"]["spec_hash"] = draw(st.text("0123456789abcdef", min_size=12, max_size=12)
                                          .filter(lambda h: h != data["task"]["spec_hash"]))
        elif where == "sha256":
            i = draw(st.integers(0, len(art["files"]) - 1))
            art["files"][i]["sha256"] = draw(
                st.text("0123456789abcdef", min_size=64, max_size=64)
                .filter(lambda h: h != arts[0]["files"][i]["sha256"]))
        else:
            d["spec"]["task"]["config"]["clearance"] = draw(
                st.floats(0.0, 1.0).filter(lambda x: x != 0.002))
    elif kind == "traversal":
        name = draw(st.sampled_from(["../x.json", "/etc/passwd", "a/b.json", "..", "../../.bashrc",
                                     "..\\x.json", "./policy.json", ".policy.json",
                                     "policy.json/../../etc/passwd", "x.json\x00", "x.pkl",
                                     "C:\\x.json", "%2e%2e%2fx.json", "w.safetensors ",
                                     "p\u00f6licy.json", "x" * 200 + ".json", "",
                                     "~/.ssh/id_rsa", "CON.json\n"]))
        art["files"][draw(st.integers(0, 1))]["name"] = name
    elif kind == "symlink":
        i = draw(st.integers(0, 1))
        name = art["files"][i]["name"]
        files[f"seed-0/{name}"] = ("symlink", draw(st.sampled_from(
            ["/etc/passwd", "../sub.json", "../seed-1/" + name, str(folder / "seed-0" / name)])))
    elif kind == "pickle":
        payload = draw(st.sampled_from([
            pickle.dumps({"w": [1.0, 2.0]}),
            b"cos\nsystem\n(S'echo never run'\ntR.",                       # never unpickled
            b"\xff" * 8 + b"{}",                                          # header length 2^64-1
            struct.pack("<Q", 2) + b"{}",                                  # no tensors
            struct.pack("<Q", 40) + b'{"w": {"dtype": "F32", "shape": [9',  # truncated header
            b"PK\x03\x04" + bytes(60),                                     # a zip (torch.save)
        ]))
        files["seed-0/policy.safetensors"] = payload
        f = next(f for f in art["files"] if f["name"] == "policy.safetensors")
        f["sha256"], f["bytes"] = hashlib.sha256(payload).hexdigest(), len(payload)
    elif kind == "truncated":
        full = json.dumps(d)
        text = full[:draw(st.integers(0, len(full) - 1))]
    elif kind == "bytes":
        raw = json.dumps(d).encode()
        at = draw(st.integers(0, len(raw)))
        files["sub.json"] = raw[:at] + draw(st.sampled_from([b"\xff", b"\xc3\x28", b"\xed\xa0\x80",
                                                             b"\xfe\xff"])) + raw[at:]
        return kind, files
    elif kind == "consistency":
        s = draw(st.integers(0, len(d["seeds"]) - 1))
        e = draw(st.integers(0, len(d["seeds"][s]["episodes"]) - 1))
        what = draw(st.sampled_from(["flip", "episode_seed", "seed", "dup_seed", "budget"]))
        if what == "flip":
            ep = d["seeds"][s]["episodes"][e]
            ep["success"] = not ep["success"]
        elif what == "episode_seed":
            d["seeds"][s]["episodes"][e]["seed"] += draw(st.integers(1, 10))
        elif what == "seed":
            d["seeds"][s]["seed"] = draw(st.integers(3, 2 ** 32 - 1))
        elif what == "dup_seed":
            d["seeds"][(s + 1) % 3] = copy.deepcopy(d["seeds"][s])
        else:
            d["seeds"][s]["train_episodes"] += 1
    elif kind in ("wide", "mismatch"):
        # The weights define the network: policy.json's architecture changed (hashes restated),
        # or weights of another shape; "wide" asks for ≈ 160 GB ([200000, 200000]) or more.
        meta = json.loads(files["seed-0/policy.json"])
        if kind == "wide":
            meta["config"]["net_arch"] = draw(st.sampled_from(
                [[200_000, 200_000], [200_000], [8, 200_000], [10 ** 9], [4096] * 64]))
        elif draw(st.booleans()):
            meta["config"]["net_arch"] = draw(st.lists(st.integers(1, 64), min_size=1,
                                                       max_size=4).filter(lambda a: a != [8, 8]))
        else:
            from safetensors.numpy import save
            arch = draw(st.lists(st.integers(1, 16), min_size=1, max_size=3)
                        .filter(lambda a: a != [8, 8]))
            files["seed-0/policy.safetensors"] = save(lh.sac_actor_tensors(arch))
        files["seed-0/policy.json"] = json.dumps(meta).encode()
        for f in art["files"]:
            f["sha256"] = hashlib.sha256(files[f"seed-0/{f['name']}"]).hexdigest()
            f["bytes"] = len(files[f"seed-0/{f['name']}"])
    elif kind == "root":
        text = draw(st.sampled_from(["[]", "null", "1", '"x"', "true", "{}",
                                     "[" + json.dumps(d) + "]"]))
    files["sub.json"] = (text if text is not None else json.dumps(d)).encode("utf-8",
                                                                             "surrogatepass")
    return kind, files


def _materialize(folder: Path, files: dict) -> None:
    folder.mkdir()
    for name, content in files.items():
        (folder / name).parent.mkdir(parents=True, exist_ok=True)
        if isinstance(content, tuple):
            os.symlink(content[1], folder / name)
        else:
            (folder / name).write_bytes(content)


def _state(root: Path) -> list:
    return sorted((str(p.relative_to(root)), p.is_symlink(), os.lstat(p).st_size,
                   os.lstat(p).st_mtime_ns) for p in root.rglob("*"))


def test_hostile_submissions(base, ppo_base, tmp_path):
    parser = OneLineParser(prog="benchmark")
    add_leaderboard_parsers(parser.add_subparsers(dest="command", required=True,
                                                  parser_class=OneLineParser))
    seen: Counter = Counter()
    work = Path(tempfile.mkdtemp(dir=tmp_path))
    top_before = sorted(os.listdir(tmp_path))
    base_before = _state(base[0].parent)
    ppo_before = _state(ppo_base[0].parent)

    @settings(max_examples=EXAMPLES, deadline=None, database=None, derandomize=True,
              suppress_health_check=list(HealthCheck))
    @given(case=hostile(base, ppo_base))
    def check(case):
        kind, files = case
        folder = work / f"case{sum(seen.values())}"
        _materialize(folder, files)
        before = _state(folder)
        sub, problems = validate_file(folder / "sub.json")
        assert sub is None, f"{kind}: accepted"
        assert problems and all(isinstance(p, str) and isinstance(m, str) and m
                                for p, m in problems), (kind, problems)
        if kind in ("wide", "mismatch"):            # refused for its architecture, one line
            [(where, msg)] = problems
            assert where == "seeds[0].artifact" and ("policy.json" in msg or "weights" in msg), msg
        if kind in PRIOR_KINDS:                     # refused for seed 0's artifact
            assert all(p.startswith("seeds[")
                       for p, _ in problems), (kind, problems)
        args = parser.parse_args(["leaderboard", "validate", str(folder / "sub.json")])
        err = io.StringIO()
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            assert args.func(args) == 2, kind
        lines = err.getvalue().splitlines()
        assert len(lines) == len(problems) + 1 and lines[-1].endswith("problem" + "s" * (
            len(problems) != 1) + ")"), (kind, lines)
        err.getvalue().encode("utf-8")                          # printable output only
        assert _state(folder) == before, f"{kind}: validate wrote into the folder"
        shutil.rmtree(folder)
        seen[kind] += 1

    check()
    total = sum(seen.values())
    print(f"hostile submissions: {total} examples, 0 crashes, all refused: {dict(seen)}")
    assert total >= MIN_EXAMPLES, seen
    assert set(seen) == set(KINDS) and min(seen.values()) >= 5, seen
    assert os.listdir(work) == []
    assert sorted(os.listdir(tmp_path)) == top_before
    assert _state(base[0].parent) == base_before
    assert _state(ppo_base[0].parent) == ppo_before


def test_hostile_folder_builds_a_board_of_skipped_files(base, tmp_path):
    """A folder of hostile files (and one valid submission) builds, listing the hostile ones as
    skipped, and writes nothing outside the output folder."""
    subs = tmp_path / "subs"
    shutil.copytree(base[0], subs)
    ok = json.loads((subs / "sub.json").read_text())
    hostile_texts = {
        "nan.json": '{"a": NaN}', "dup.json": '{"a": 1, "a": 1}', "deep.json": "[" * 50000,
        "trunc.json": json.dumps(ok)[:500], "huge.json": '{"x": "' + "y" * 100_000 + '"}',
        "types.json": json.dumps({**ok, "seeds": "three"}),
        "evil.json": json.dumps({**ok, "method": {**ok["method"],
                                                  "name": "<img src=x onerror=alert(1)>",
                                                  "links": ["javascript:alert(1)"]}}),
    }
    for n, t in hostile_texts.items():
        (subs / n).write_text(t)
    (subs / "bin.json").write_bytes(b"\x80\x04\x95")
    os.symlink("/etc/passwd", subs / "link.json")
    before = _state(subs)
    top = sorted(os.listdir(tmp_path))
    out = build_board(subs, tmp_path / "site", reps=20)
    board = json.loads((out / "board.json").read_text())
    assert [r["file"] for r in board["rows"]] == ["sub.json"]
    assert {s["file"] for s in board["skipped"]} == set(hostile_texts) | {"bin.json", "link.json"}
    assert "<img src=x" not in (out / "index.html").read_text()
    assert _state(subs) == before
    assert sorted(os.listdir(tmp_path)) == sorted(top + ["site"])
