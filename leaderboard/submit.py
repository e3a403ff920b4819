"""Building a submission from result records (``benchmark submit``).

``build_submission`` takes the ok records of **one configuration** — one task, method, engine,
protocol and resolved spec (``spec_hash``), made by one code identity — and turns them into a
``Submission``. It refuses (``SubmissionError``, saying what differs and what to do) failed
records, records of mixed configurations or code, a seed given twice, and fewer than
``MIN_SEEDS`` (3) seeds: an IQM and its bootstrap CI over one or two runs say nothing, and the
board would rank on noise.

Optionally every seed's policy (``policies``: seed → a learner's checkpoint directory, a
record's ``extra.checkpoint``): each ``policy.json`` must name a registered policy class, the
seed it is given for, and come from the same spec as the records (or, for records of ``benchmark
eval``, the spec the evaluated policy was trained under). Only its plain ``*.json`` and
``*.safetensors`` files are taken (never pickles or other files) — for a residual-PPO policy also
its BC prior, ``prior/policy.json`` and ``prior/policy.safetensors`` (``policy.json`` lists the
folder as ``prior/``); the weights must be the network ``policy.json`` describes
(``architecture``). Policies for some seeds only are refused: ``verify``
re-measures every seed a submission claims.

``write_submission`` writes seed ``s``'s files into ``seed-<s>/`` beside the submission (each via
a temp file, its SHA-256 checked again) and then the submission JSON, atomically; a reader who
sees the JSON sees its policies. It refuses to overwrite a different file of the same name
(another submission's): give each submission its own folder.
"""

from __future__ import annotations

import datetime as dt
import hashlib
import json
import os
import re
import stat
from pathlib import Path
from typing import Iterable, Mapping, Sequence

from pydantic import ValidationError

from resbench.args import UsageError
from resbench.leaderboard.problems import error_problems
from resbench.leaderboard.schema import (ARTIFACT_SUFFIXES, FILE_NAME_PATTERN, MAX_ARTIFACT_BYTES,
                                         MAX_FILES, MIN_SEEDS, POLICY_SIDECAR, PRIOR_CLASSES,
                                         PRIOR_DIR, PRIOR_FILES, SCHEMA_VERSION, Submission,
                                         seed_folder)
from resbench.leaderboard.validate import (MAX_SIDECAR_BYTES, accepted_policy_specs,
                                           read_json_file, safetensors_problem)
from resbench.results.records import RecordError, spec_difference, validate_record
from resbench.core.atomic import atomic_write

_FILE_NAME_RE = re.compile(FILE_NAME_PATTERN)


class SubmissionError(UsageError):
    """Records or an artifact that cannot make one submission; the message says why."""


def _one(records: Sequence[dict], what: str, get, hint: str) -> object:
    values = {json.dumps(get(r), sort_keys=True) for r in records}
    if len(values) > 1:
        shown = ", ".join(sorted(values)[:4])
        raise SubmissionError(f"the records mix {len(values)} {what}s ({shown}); a submission is "
                              f"one configuration: {hint}")
    return get(records[0])


def build_submission(records: Iterable[dict], method_name: str, description: str = "",
                     links: Sequence[str] = (),
                     policies: Mapping[int, Path | str] | None = None,
                     created: dt.datetime | None = None) -> Submission:
    """The submission of ``records`` (module docstring), shown as ``method_name``.

    Args:
        records: result records (``resbench.results.records``) of one configuration.
        method_name: display name on the board (any text up to 80 characters).
        description: what the method is (up to 1000 characters).
        links: http(s) URLs (paper, code), at most 10.
        policies: seed → checkpoint directory of that seed's run, for every seed; or ``None``.
        created: submission time (default: now, UTC).
    """
    recs = list(records)
    if not recs:
        raise SubmissionError("no records given: pass the --out directory of `benchmark run` "
                              "for one task, method and engine")
    for r in recs:
        try:
            validate_record(r)
        except RecordError as e:
            raise SubmissionError(f"invalid record: {e}") from None
        if r["status"] != "ok":
            c, err = r["cell"], r.get("error") or {}
            raise SubmissionError(f"the record of {c['task']}/{c['method']}/{c['backend']} seed "
                                  f"{c['seed']} is of a failed run ({err.get('message', '')}); "
                                  f"rerun that seed or leave its record out")
    where = "pass the directory of one (RUNS/<task>/<method>/<backend>)"
    _one(recs, "task", lambda r: r["cell"]["task"], where)
    _one(recs, "method", lambda r: r["cell"]["method"], where)
    _one(recs, "engine", lambda r: r["cell"]["backend"], where)
    _one(recs, "protocol", lambda r: r["spec"]["protocol"], "rerun the other seeds under one "
         "protocol (the same --set protocol.* values)")
    hashes = sorted({r["spec_hash"] for r in recs})
    if len(hashes) > 1:
        a = next(r for r in recs if r["spec_hash"] == hashes[0])
        b = next(r for r in recs if r["spec_hash"] == hashes[1])
        raise SubmissionError(f"the records mix {len(hashes)} resolved specs "
                              f"({', '.join(hashes)}): {spec_difference(a['spec'], b['spec'])}; "
                              f"rerun them with the same settings")
    # One code: the source hash and versions (``provenance.same_code``); records of one source
    # made at two commits (a commit that did not touch the package) are the same code.
    _one(recs, "code identitie", lambda r: [r["code"].get("source_hash"),
                                            r["code"].get("versions")],
         "rerun the seeds made by older code (benchmark run reruns stale records)")
    _one(recs, "engine version", lambda r: r["engine"].get("version"), "rerun them on one "
         "engine version")
    seeds = [r["cell"]["seed"] for r in recs]
    dup = sorted({s for s in seeds if seeds.count(s) > 1})
    if dup:
        raise SubmissionError(f"seed(s) {dup} appear in more than one record; keep one record "
                              f"per seed")
    if len(seeds) < MIN_SEEDS:
        raise SubmissionError(f"{len(seeds)} seed(s) {sorted(seeds)}; a submission needs at least "
                              f"{MIN_SEEDS} (run more: --seeds 0-{MIN_SEEDS - 1})")
    recs.sort(key=lambda r: r["cell"]["seed"])
    first = recs[0]
    code = first["code"]
    commits = {r["code"].get("git_commit") for r in recs}
    newest = max(recs, key=lambda r: r["created"])["code"]   # the commit named, if several
    data = {
        "schema_version": SCHEMA_VERSION,
        "task": {"id": first["spec"]["task"]["id"], "version": first["spec"]["task"]["version"],
                 "spec_hash": first["spec_hash"]},
        "protocol": {k: first["spec"]["protocol"][k] for k in ("name", "version",
                                                               "eval_episodes")},
        "method": {"name": method_name, "description": description, "links": list(links)},
        "backend": {"name": first["cell"]["backend"],
                    "version": str(first["engine"].get("version") or "unknown")},
        "seeds": [_seed_entry(r) for r in recs],
        "versions": dict(code.get("versions") or {}),
        "code": {"source_hash": code["source_hash"],
                 "git_commit": newest.get("git_commit") if len(commits) > 1 else
                 code.get("git_commit"),
                 "git_dirty": any(bool(r["code"].get("git_dirty")) for r in recs)},
        "created": (created or dt.datetime.now(dt.timezone.utc)).isoformat(),
        "spec": first["spec"],
    }
    try:
        sub = Submission.model_validate(data)
    except ValidationError as e:
        raise SubmissionError(_first_problems(e, "the records do not make a valid submission")) \
            from None
    if policies is None:
        return sub
    missing = sorted(set(seeds) - set(policies))
    if missing or set(policies) - set(seeds):
        raise SubmissionError(f"policies for seeds {sorted(policies)}, records of seeds "
                              f"{sorted(seeds)}: give every seed's policy (missing {missing})")
    data = sub.to_json_dict()
    for entry in data["seeds"]:
        entry["artifact"] = _artifact(Path(policies[entry["seed"]]), sub, entry["seed"])
    try:
        return Submission.model_validate(data)
    except ValidationError as e:
        raise SubmissionError(_first_problems(e, "the policies")) from None


def _first_problems(e: ValidationError, what: str) -> str:
    probs = error_problems(e)
    shown = "; ".join(f"{p}: {m}" for p, m in probs[:3])
    more = f" (and {len(probs) - 3} more)" if len(probs) > 3 else ""
    return f"{what}: {shown}{more}"


def _seed_entry(rec: dict) -> dict:
    return {
        "seed": rec["cell"]["seed"], "train_episodes": rec["cell"]["train_episodes"],
        "success_rate": rec["success_rate"],
        "episodes": [{k: e[k] for k in ("seed", "success", "return", "length")}
                     for e in rec["episodes"]],
        "curve": [{k: c[k] for k in ("train_episodes", "success_rate", "eval_episodes")}
                  for c in rec["curve"]],
    }


def artifact_dir_of(path: Path | str) -> Path:
    """The checkpoint directory ``path`` names: the directory itself, or a record's
    ``extra.checkpoint``."""
    path = Path(path)
    if path.is_file() and path.suffix == ".json" and path.name != POLICY_SIDECAR:
        from resbench.evaluate import PolicyError, checkpoint_of_record
        try:
            path = checkpoint_of_record(path, "--artifact")
        except PolicyError as e:
            raise SubmissionError(str(e)) from None
    if not path.is_dir():
        raise SubmissionError(f"--artifact {path}: not a checkpoint directory or a record of a "
                              f"learner's run (see its extra.checkpoint)")
    return path


def policies_of_records(records: Iterable[dict]) -> dict[int, Path]:
    """Seed → the checkpoint directory its record names (``extra.checkpoint``); every record
    must name one (``SubmissionError`` otherwise)."""
    out: dict[int, Path] = {}
    for r in records:
        ckpt = (r.get("extra") or {}).get("checkpoint")
        seed = r["cell"]["seed"]
        if not ckpt:
            raise SubmissionError(f"--policies: the record of seed {seed} names no saved policy "
                                  f"(fixed methods, and runs without --out, save none); submit "
                                  f"without --policies (claims only) or rerun that seed")
        out[seed] = Path(ckpt)
    return out


def artifact_files(folder: Path, listed: object, policy_class: str | None = None) -> list[Path]:
    """The files an artifact takes from a checkpoint directory: ``policy.json`` and the files
    it lists (``files``: the saved policy, not the training state), each a plain regular file
    (no symlink) named like ``FILE_NAME_PATTERN`` with a suffix in ``ARTIFACT_SUFFIXES``; for a
    policy class of ``PRIOR_CLASSES`` (residual PPO), whose ``files`` list ``prior/``, also
    ``PRIOR_FILES`` from the real folder ``prior/`` (nothing else of it)."""
    if not isinstance(listed, list) or not all(isinstance(n, str) for n in listed):
        raise SubmissionError(f"--artifact {folder}: {POLICY_SIDECAR} lists no policy files "
                              f"(\"files\"); rerun the training with this version")
    names = sorted(set(listed) - {POLICY_SIDECAR})
    prior: list[str] = []
    if policy_class in PRIOR_CLASSES:
        if f"{PRIOR_DIR}/" not in names:
            raise SubmissionError(f"--artifact {folder}: a {policy_class} policy's "
                                  f"{POLICY_SIDECAR} lists its prior folder ({PRIOR_DIR}/)")
        names.remove(f"{PRIOR_DIR}/")
        try:
            real_dir = stat.S_ISDIR(os.lstat(folder / PRIOR_DIR).st_mode)
        except OSError:
            real_dir = False
        if not real_dir:
            raise SubmissionError(f"--artifact {folder}: {PRIOR_DIR}/ is not a folder of the "
                                  f"checkpoint directory (a symbolic link or missing)")
        prior = list(PRIOR_FILES)
    out = []
    for name in [POLICY_SIDECAR, *names, *prior]:
        p = folder / name
        ok = (_FILE_NAME_RE.fullmatch(name) or name in prior) and ".." not in name and \
            p.suffix in ARTIFACT_SUFFIXES
        try:
            regular = stat.S_ISREG(os.lstat(p).st_mode)
        except OSError:
            regular = False
        if not ok or not regular:
            raise SubmissionError(f"--artifact {folder}: {name!r} is not a plain .json or "
                                  f".safetensors file of the checkpoint directory")
        out.append(p)
    return out


def _sha256_file(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while chunk := f.read(1 << 20):
            h.update(chunk)
    return h.hexdigest()


def _artifact(folder: Path, sub: Submission, seed: int) -> dict:
    where = f"seed {seed}'s policy {folder}"
    meta, problems = read_json_file(folder / POLICY_SIDECAR, MAX_SIDECAR_BYTES)
    if problems or not isinstance(meta, dict):
        why = problems[0][1] if problems else "not a JSON object"
        raise SubmissionError(f"{where}: no readable {POLICY_SIDECAR} ({why}); pass the "
                              f"checkpoint directory a learner's run printed")
    from resbench.baselines.methods import POLICY_LOADERS
    cls = meta.get("policy_class")
    if cls not in POLICY_LOADERS:
        raise SubmissionError(f"{where}: policy class {cls!r} is not registered; known: "
                              f"{', '.join(sorted(POLICY_LOADERS))}")
    allowed = accepted_policy_specs(sub)
    if meta.get("spec_hash") not in allowed or meta.get("task") != sub.task.id:
        raise SubmissionError(f"{where}: the policy was trained on {meta.get('task')!r} spec "
                              f"{meta.get('spec_hash')!r}, not by these records' runs "
                              f"({sub.task.id} spec {' or '.join(sorted(allowed))})")
    if meta.get("seed") != seed:
        raise SubmissionError(f"{where}: the policy of seed {meta.get('seed')!r}, given for seed "
                              f"{seed}")
    files = artifact_files(folder, meta.get("files"), cls)
    if len(files) > MAX_FILES:
        raise SubmissionError(f"{where}: {len(files)} files; an artifact holds at most "
                              f"{MAX_FILES}")
    entries = []
    for p in files:
        name = p.relative_to(folder).as_posix()
        size = p.stat().st_size
        if size > MAX_ARTIFACT_BYTES:
            raise SubmissionError(f"{where}: {name} has {size} bytes; at most "
                                  f"{MAX_ARTIFACT_BYTES}")
        if p.suffix == ".safetensors":
            why = safetensors_problem(p)
            if why:
                raise SubmissionError(f"{where}: {name}: {why}")
        entries.append({"name": name, "sha256": _sha256_file(p), "bytes": size})
    from resbench.leaderboard.validate import architecture_problems
    for _, msg in architecture_problems(cls, folder, where,
                                        {e["name"]: e["sha256"] for e in entries}):
        raise SubmissionError(f"{where}: {msg}")
    return {"policy_class": cls, "files": entries}


def write_submission(sub: Submission, out_path: Path | str,
                     policies: Mapping[int, Path | str] | None = None) -> Path:
    """Write ``sub`` to ``out_path`` (``.json``) and, if it carries policies, copy seed ``s``'s
    files from ``policies[s]`` into ``seed-<s>/`` beside it (module docstring). Returns
    ``out_path``."""
    out = Path(out_path)
    if out.suffix != ".json":
        raise SubmissionError(f"--out {out}: a submission is a .json file")
    if out.is_dir():
        raise SubmissionError(f"--out {out}: is a directory; give a file name like "
                              f"{out}/submission.json")
    copies: list[tuple[Path, Path, str, int]] = []
    if sub.has_policies:
        if policies is None:
            raise SubmissionError("the submission carries policies: pass the checkpoint "
                                  "directories it was built from")
        for s in sub.seeds:
            src_dir, dest_dir = Path(policies[s.seed]), out.parent / seed_folder(s.seed)
            for d in {dest_dir, *(dest_dir / f.name.rsplit("/", 1)[0]
                                  for f in s.artifact.files if "/" in f.name)}:
                if d.is_symlink() or (d.exists() and not d.is_dir()):
                    raise SubmissionError(f"{d} exists and is not a folder; write each "
                                          f"submission into its own folder")
            for f in s.artifact.files:
                src, dest = src_dir / f.name, dest_dir / f.name
                if os.path.lexists(dest):
                    if dest.is_symlink() or not dest.is_file() or _sha256_file(dest) != f.sha256:
                        raise SubmissionError(f"{dest} exists and is not seed {s.seed}'s "
                                              f"{f.name}; write each submission into its own "
                                              f"folder")
                else:
                    copies.append((src, dest, f.sha256, f.bytes))
    for _, dest, _, _ in copies:
        dest.parent.mkdir(parents=True, exist_ok=True)
    for src, dest, digest, size in copies:
        _copy_checked(src, dest, digest, size)
    with atomic_write(out) as fh:
        json.dump(sub.to_json_dict(), fh, indent=1, allow_nan=False, ensure_ascii=False)
        fh.write("\n")
    return out


def _copy_checked(src: Path, dest: Path, digest: str, size: int) -> None:
    h = hashlib.sha256()
    n = 0
    try:
        with open(src, "rb") as fi, atomic_write(dest, "wb") as fo:
            while chunk := fi.read(1 << 20):
                h.update(chunk)
                n += len(chunk)
                fo.write(chunk)
            if h.hexdigest() != digest or n != size:
                raise SubmissionError(f"{src} changed since the submission was built (SHA-256 "
                                      f"or size differ); build it again")
    except OSError as e:
        raise SubmissionError(f"cannot copy {src} to {dest}: {e.strerror or e}") from None
