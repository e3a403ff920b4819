"""``benchmark leaderboard verify``: re-measure a submission's policy on hidden seeds.

What is checked
---------------
A submission claims per-seed success rates on the protocol's public evaluation set; its
optional artifact is the policy of one of those seeds (``policy.json`` says which). ``verify``

1. validates the file and its artifact (``validate.validate_file``: nothing in it is executed or
   unpickled; the policy class must be one of ``POLICY_LOADERS``);
2. requires the submission's task spec to be the benchmark's own (the registered task with its
   default config, resolved now) — a policy scored on a modified task is not on this board;
3. loads the policy with its registered loader and runs it, on the submission's engine, on
   ``hidden_sets`` × ``eval_episodes`` **hidden** episodes: reset seeds of the protocol's HIDDEN
   stream (``Protocol.hidden_seeds``) for roots derived from a secret the board operator holds::

       root_k = int.from_bytes(HMAC-SHA256(secret, "resbench-hidden/<task id>/<k>")[:4], "big")

   so neither the repository nor the submission can know them;
4. computes the 95 % Wilson score interval of the re-measured success rate (a binomial
   proportion over all hidden episodes; it is exact enough at 100 episodes and, unlike a
   percentile bootstrap, not degenerate at 0 or 1), and marks the entry **verified** when the
   claimed success rate of the artifact's seed lies inside it.

The result is one entry of the verification file (``resbench.leaderboard.verifications``),
written atomically and merged into an existing file.
"""

from __future__ import annotations

import hashlib
import hmac
import math
import os
from pathlib import Path

from resbench.args import UsageError
from resbench.leaderboard.schema import POLICY_SIDECAR
from resbench.leaderboard.validate import validate_file

SECRET_ENV = "RESBENCH_BOARD_SECRET"
"""Environment variable holding the operator's secret (or use ``--secret-file``)."""
Z95 = 1.959963984540054


class VerifyError(UsageError):
    """A submission that cannot be verified as asked; the message says why."""


def hidden_root(secret: bytes, task_id: str, k: int) -> int:
    """Root seed of hidden set ``k`` of ``task_id`` (module docstring), in [0, 2³²)."""
    if not secret:
        raise VerifyError("the board secret is empty")
    mac = hmac.new(secret, f"resbench-hidden/{task_id}/{k}".encode(), hashlib.sha256)
    return int.from_bytes(mac.digest()[:4], "big")


def wilson_interval(successes: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion (E. B. Wilson, JASA 1927)::

        centre = (p̂ + z²/2n) / (1 + z²/n),  half = z √(p̂(1−p̂)/n + z²/4n²) / (1 + z²/n)
    """
    if n < 1 or not 0 <= successes <= n:
        raise ValueError(f"need 0 <= successes <= n and n >= 1, got {successes}/{n}")
    p = successes / n
    denom = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    lo = 0.0 if successes == 0 else max(0.0, centre - half)     # exact at the ends (no
    hi = 1.0 if successes == n else min(1.0, centre + half)     # rounding below 0 / above 1)
    return lo, hi


def read_secret(secret_file: str | None) -> bytes:
    """The operator's secret: the file's bytes, else ``$RESBENCH_BOARD_SECRET``."""
    if secret_file:
        try:
            secret = Path(secret_file).read_bytes().strip()
        except OSError as e:
            raise VerifyError(f"--secret-file {secret_file}: {e.strerror}") from None
    else:
        secret = os.environ.get(SECRET_ENV, "").encode()
    if len(secret) < 16:
        raise VerifyError(f"verify needs the board operator's secret (at least 16 bytes): "
                          f"--secret-file FILE or ${SECRET_ENV}")
    return secret


def _standard_task(sub) -> None:
    """Refuse a submission whose task is not the registered one at its default config, judged
    as records are (``resbench.cell.spec_identity``: code locations and task fields at their
    neutral value, e.g. solver iterations added since, left out)."""
    from resbench.cell import Cell, resolve_cell, spec_identity
    spec = sub.spec
    rc = resolve_cell(Cell(task=spec.task.id, method="promp", backend=spec.backend, seed=0))
    mine = spec.task.model_dump(mode="json", by_alias=True)
    if spec_identity({"task": mine}) != spec_identity({"task": rc.task}):
        from resbench.results.records import spec_difference
        raise VerifyError(f"the submission's task spec is not the benchmark's "
                          f"({spec_difference(rc.task, mine)}); only the registered task with "
                          f"its default config is verified")


def verify_submission(path: Path | str, secret: bytes, hidden_sets: int = 2,
                      progress=None) -> dict:
    """Re-measure the submission at ``path``; return its verification entry (module docstring).

    Raises ``VerifyError`` when the file is invalid, has no artifact, or is not on the
    benchmark's task.
    """
    from resbench.baselines.base import evaluate
    from resbench.baselines.methods import POLICY_LOADERS
    from resbench.cell import Cell, ResolvedCell
    from resbench.datasets import demos_for
    from resbench.runner import build_task_config, make_env_factory
    from resbench.core.entry_points import load_entry_point

    path = Path(path)
    if not 1 <= hidden_sets <= 20:
        raise VerifyError(f"--hidden-sets {hidden_sets}: must be in [1, 20]")
    raw = path.read_bytes() if path.is_file() else b""
    sub, problems = validate_file(path)
    if sub is None:
        first = "; ".join(f"{p}: {m}" for p, m in problems[:3])
        raise VerifyError(f"{path} is not a valid submission ({len(problems)} problem(s): "
                          f"{first}); run `benchmark leaderboard validate {path}`")
    if sub.artifact is None:
        raise VerifyError(f"{path} has no policy artifact: only claimed numbers, nothing to "
                          f"re-measure (benchmark submit --artifact CHECKPOINT)")
    _standard_task(sub)
    folder = path.parent
    from resbench.leaderboard.validate import MAX_SIDECAR_BYTES, read_json_file
    side = folder / POLICY_SIDECAR
    meta, problems = read_json_file(side, MAX_SIDECAR_BYTES)
    if problems or not isinstance(meta, dict):
        raise VerifyError(f"{side}: {problems[:1] or 'not a JSON object'}")
    seed = meta.get("seed")
    claimed = {s.seed: s.success_rate for s in sub.seeds}
    if seed not in claimed:
        raise VerifyError(f"the artifact is the policy of seed {seed!r}, which the submission "
                          f"does not list (seeds {sorted(claimed)})")
    spec = sub.spec.model_dump(mode="json", by_alias=True)
    rc = ResolvedCell(cell=Cell(task=spec["task"]["id"], method=spec["method"]["name"],
                                backend=spec["backend"], seed=seed),
                      task=spec["task"], method=spec["method"], protocol=spec["protocol"])
    tspec, cfg = build_task_config(rc)
    loader = load_entry_point(POLICY_LOADERS[sub.artifact.policy_class])
    try:
        policy, _ = loader(folder, lambda n, s: demos_for(tspec, cfg, n, s),
                           cfg.episode_steps)
    except ValueError as e:
        raise VerifyError(f"{path}: the artifact does not load: {e}") from None
    protocol = rc.protocol_obj
    seeds = [s for k in range(hidden_sets)
             for s in protocol.hidden_seeds(hidden_root(secret, rc.cell.task, k))]
    env = make_env_factory(rc)()
    try:
        outs = evaluate(env, policy, seeds, progress)
    finally:
        env.close()
    wins = sum(o.success for o in outs)
    lo, hi = wilson_interval(wins, len(outs))
    c = claimed[seed]
    return {"verified": bool(lo <= c <= hi), "claimed": c, "remeasured": wins / len(outs),
            "remeasured_ci": [lo, hi], "hidden_episodes": len(outs), "seed": seed,
            "submission_sha256": hashlib.sha256(raw).hexdigest(),
            "detail": f"seed {seed}'s policy: claimed {c:.3f} on the public set, "
                      f"{wins}/{len(outs)} on hidden episodes, 95% Wilson CI "
                      f"[{lo:.3f}, {hi:.3f}]"}


def add_verify_args(p) -> None:
    """Arguments of ``benchmark leaderboard verify`` (``add_leaderboard_parsers(verify_cmd=)``)."""
    from resbench.args import positive_int
    p.add_argument("file", metavar="SUBMISSION.json")
    p.add_argument("--secret-file", metavar="FILE",
                   help=f"the board operator's secret (default: ${SECRET_ENV})")
    p.add_argument("--hidden-sets", type=positive_int, default=2, metavar="K",
                   help="hidden sets of the protocol's eval_episodes each (default 2)")
    p.add_argument("--out", required=True, metavar="verifications.json",
                   help="verification file to write or update (read by leaderboard build)")
    p.add_argument("--key", metavar="NAME",
                   help="entry name: the submission's path relative to the board's "
                        "SUBMISSIONS_DIR (default: its file name)")
    p.set_defaults(func=cmd_verify)


def cmd_verify(args) -> int:
    """Verify one submission and merge its entry into ``--out``; prints the outcome."""
    from resbench.leaderboard.verifications import (VerificationEntry, load_verifications,
                                                    write_verifications)
    secret = read_secret(args.secret_file)
    out = Path(args.out)
    entries = load_verifications(out) if out.exists() else {}
    entry = verify_submission(args.file, secret, args.hidden_sets)
    key = args.key or Path(args.file).name
    entries[key] = VerificationEntry(**entry)
    write_verifications(out, entries)
    print(f"{key}: {'VERIFIED' if entry['verified'] else 'NOT verified'} — {entry['detail']}")
    print(f"verification -> {out}")
    return 0
