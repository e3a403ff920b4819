"""``benchmark leaderboard verify``: re-measure every seed's policy on hidden episodes.

What is checked
---------------
A submission claims per seed the outcomes of the protocol's public evaluation episodes and
carries each seed's policy (``seed-<s>/``, ``resbench.leaderboard.schema``). ``verify``

1. validates the file and its policies (``validate.validate_file``: nothing in it is executed or
   unpickled; the policy class must be one of ``POLICY_LOADERS``; the weights must be the network
   ``policy.json`` describes, within the schema's caps — ``architecture``; a residual-PPO
   policy's BC prior, in ``seed-<s>/prior/``, the network ``prior/policy.json`` describes);
2. requires the submission's task spec to be the benchmark's own (the registered task with its
   default config, resolved now) — a policy scored on a modified task is not on this board;
3. per seed ``s``, loads that seed's policy with its registered loader and runs it, on the
   submission's engine, on ``hidden_sets`` × ``eval_episodes`` **hidden** episodes of its own:
   reset seeds of the protocol's HIDDEN stream (``Protocol.hidden_seeds``) for roots derived from
   a secret the board operator holds::

       root_{s,k} = int.from_bytes(HMAC-SHA256(secret, "resbench-hidden/<task>/seed-<s>/<k>")[:4],
                                   "big")

   so neither the repository nor the submission can know them;
4. tests the claims of all seeds against the re-measurements with one test that controls the
   family-wise error over the seeds (``resbench.leaderboard.agreement``: per-seed Fisher exact
   tests plus a pooled exact stratified test, Holm–Bonferroni at α = 0.05);
5. **replays the claimed public episodes**: each seed's policy is run again on the public reset
   seeds its claim lists, and each episode's success is compared with the claimed one. The
   suite's evaluation is deterministic (a record's episodes replay bit for bit from its policy
   and seeds; the image check compares them across machines), so an honest claim replays
   exactly; ``REPLAY_TOLERANCE`` (1 episode a seed) leaves room for an engine build whose floats
   differ on one borderline episode.

The entry is **verified** when the test rejects no hypothesis **and** no seed's replay differs
from its claim on more than ``REPLAY_TOLERANCE`` episodes. The replay is what catches an
inflation too small for any statistical test on 50-episode claims: a +0.1 claim on every seed
is 5 flipped episodes a seed, caught every time; what stays undetectable is one flipped episode
a seed (+0.02), which the tolerance allows.

Hidden episodes per seed: ``HIDDEN_SETS`` × 50 = 200 by default. Measured by
``python -m resbench.leaderboard.power`` (``results/leaderboard/verify_power.json``): with 200 the
false-alarm rate on honest submissions is 2.0–3.4 % (≤ 5 % by construction), the
partial-inflation cheat (seed 0 honest, the others claimed at 0.9) is caught in 99.6–100 % of
trials, and a +0.1 claim on every seed by the test alone in 42–89 % only (3–5 seeds; 2000
trials per case) — the claims are themselves 50-episode samples, so no number of hidden
episodes makes that cheat reliably visible (500 raise it by ≈ 0.05–0.15); the replay (5.)
catches it always. The board never ranks the claim: its score is the re-measured one.

The result is one entry of the verification file (``resbench.leaderboard.verifications``),
written atomically and merged into an existing file. Exit status (``cmd_verify``): 0 verified,
1 not verified (the entry is written either way), 2 for a file that cannot be verified (invalid,
no policies, another task config, a policy that does not load).
"""

from __future__ import annotations

import datetime as dt
import hashlib
import hmac
import math
import os
from pathlib import Path
from typing import Callable, Sequence

from resbench.args import UsageError
from resbench.leaderboard.agreement import (ALPHA, REPLAY_TOLERANCE, TEST_NAME, SeedCounts,
                                            agreement)
from resbench.leaderboard.schema import Submission, seed_folder
from resbench.leaderboard.validate import validate_file

SECRET_ENV = "RESBENCH_BOARD_SECRET"
"""Environment variable holding the operator's secret (or use ``--secret-file``)."""
HIDDEN_SETS = 4
"""Hidden sets of ``eval_episodes`` (50) episodes per seed: 200 hidden episodes (module
docstring)."""
Z95 = 1.959963984540054
REPLAY_RULE = f"public replay: at most {REPLAY_TOLERANCE} episode a seed differs"

RunPolicy = Callable[[Submission, Path, int, Sequence[int]], list[bool]]
"""``(submission, folder, seed, reset seeds) -> successes``: runs seed ``seed``'s policy."""


class VerifyError(UsageError):
    """A submission that cannot be verified as asked; the message says why."""


def hidden_root(secret: bytes, task_id: str, seed: int, k: int) -> int:
    """Root of hidden set ``k`` of seed ``seed``'s policy on ``task_id`` (module docstring), in
    [0, 2³²)."""
    if not secret:
        raise VerifyError("the board secret is empty")
    mac = hmac.new(secret, f"resbench-hidden/{task_id}/seed-{seed}/{k}".encode(),
                   hashlib.sha256)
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


def run_policy(sub: Submission, folder: Path, seed: int, reset_seeds: Sequence[int],
               progress=None) -> list[bool]:
    """Load seed ``seed``'s policy from ``folder/seed-<seed>/`` with its registered loader and
    run it on the submission's engine on ``reset_seeds``; the episodes' successes."""
    from resbench.baselines.base import evaluate
    from resbench.baselines.methods import POLICY_LOADERS
    from resbench.cell import Cell, ResolvedCell
    from resbench.core.entry_points import load_entry_point
    from resbench.datasets import demos_for
    from resbench.runner import build_task_config, make_env_factory
    from resbench.cell import resolve_cell
    spec = sub.spec.model_dump(mode="json", by_alias=True)
    # the benchmark's task as resolved today (``_standard_task`` checked that the submission's
    # is the same one): a submission made before a neutral field existed runs on it unchanged
    today = resolve_cell(Cell(task=spec["task"]["id"], method="promp", backend=spec["backend"],
                              seed=0)).task
    rc = ResolvedCell(cell=Cell(task=spec["task"]["id"], method=spec["method"]["name"],
                                backend=spec["backend"], seed=seed),
                      task=today, method=spec["method"], protocol=spec["protocol"])
    tspec, cfg = build_task_config(rc)
    loader = load_entry_point(POLICY_LOADERS[sub.policy_class])
    try:
        policy, _ = loader(folder / seed_folder(seed),
                           lambda n, s: demos_for(tspec, cfg, n, s), cfg.episode_steps)
    except ValueError as e:
        raise VerifyError(f"seed {seed}'s policy does not load: {e}") from None
    env = make_env_factory(rc)()
    try:
        return [bool(o.success) for o in evaluate(env, policy, list(reset_seeds), progress)]
    finally:
        env.close()


def entry_of(sub: Submission, submission_sha256: str,
             hidden: dict[int, tuple[int, int]], replay: dict[int, int],
             checked: dt.datetime | None = None) -> dict:
    """The verification entry (``verifications.VerificationEntry`` fields) of ``sub`` given the
    re-measured ``hidden[seed] = (successes, episodes)`` of every seed and ``replay[seed]``, the
    public episodes whose replayed success differs from the claimed one."""
    counts = [SeedCounts(s.seed, sum(e.success for e in s.episodes), len(s.episodes),
                         *hidden[s.seed]) for s in sub.seeds]
    a = agreement(counts, ALPHA)
    seeds = [{"seed": c.seed, "claimed_successes": c.claimed_successes,
              "public_episodes": c.public_episodes, "hidden_successes": c.hidden_successes,
              "hidden_episodes": c.hidden_episodes, "p_value": p,
              "rejected": c.seed in a.rejected_seeds, "replay_mismatches": replay[c.seed]}
             for c, p in zip(counts, a.seed_p)]
    shown = ", ".join(f"seed {c.seed} {c.claimed_successes}/{c.public_episodes} vs "
                      f"{c.hidden_successes}/{c.hidden_episodes}" for c in counts[:6])
    why = ("claims agree with the re-measurements" if a.verified else
           "disagree: " + ", ".join([f"seed {s}" for s in a.rejected_seeds]
                                    + (["pooled over the seeds"] if a.pooled_rejected else [])))
    off = [(c.seed, replay[c.seed]) for c in counts if replay[c.seed] > REPLAY_TOLERANCE]
    why += ("; the public episodes replay as claimed" if not off else
            "; the public episodes do not replay as claimed: "
            + ", ".join(f"seed {s} on {k} of {len(sub.seeds[0].episodes)}" for s, k in off))
    return {"verified": a.verified and not off, "test": f"{TEST_NAME}; {REPLAY_RULE}",
            "alpha": a.alpha, "seeds": seeds,
            "pooled_p": a.pooled_p, "submission_sha256": submission_sha256,
            "checked": (checked or dt.datetime.now(dt.timezone.utc)).isoformat(),
            "detail": f"{why} (claimed public vs hidden successes: {shown}"
                      f"{', …' if len(counts) > 6 else ''}; smallest p "
                      f"{min(a.seed_p + (a.pooled_p,)):.2g})"}


def verify_submission(path: Path | str, secret: bytes, hidden_sets: int = HIDDEN_SETS,
                      progress=None, runner: RunPolicy | None = None) -> dict:
    """Re-measure every seed of the submission at ``path``; return its verification entry
    (module docstring). ``runner`` runs one seed's policy (default ``run_policy``: its loader on
    the real engine; tests pass a simulated one).

    Raises ``VerifyError`` when the file is invalid, has no policies, or is not on the
    benchmark's task.
    """
    path = Path(path)
    if not 1 <= hidden_sets <= 40:
        raise VerifyError(f"--hidden-sets {hidden_sets}: must be in [1, 40]")
    sub, problems = validate_file(path)
    if sub is None:
        first = "; ".join(f"{p}: {m}" for p, m in problems[:3])
        raise VerifyError(f"{path} is not a valid submission ({len(problems)} problem(s): "
                          f"{first}); run `benchmark leaderboard validate {path}`")
    if not sub.has_policies:
        raise VerifyError(f"{path} carries no policies: only claimed numbers, nothing to "
                          f"re-measure (benchmark submit RUNS --policies)")
    raw = path.read_bytes()
    _standard_task(sub)
    from resbench.protocol import Protocol
    p = sub.spec.protocol
    protocol = Protocol(eval_episodes=p.eval_episodes, curve_every=p.curve_every,
                        curve_episodes=p.curve_episodes)
    run = runner or (lambda s, f, seed, seeds: run_policy(s, f, seed, seeds, progress))
    hidden: dict[int, tuple[int, int]] = {}
    replay: dict[int, int] = {}
    for s in sub.seeds:
        public = [e.seed for e in s.episodes]
        again = run(sub, path.parent, s.seed, public)
        if len(again) != len(public):
            raise VerifyError(f"seed {s.seed}: {len(again)} outcomes for {len(public)} "
                              f"public episodes")
        replay[s.seed] = sum(bool(o) != e.success for o, e in zip(again, s.episodes))
        seeds = [x for k in range(hidden_sets)
                 for x in protocol.hidden_seeds(hidden_root(secret, sub.task.id, s.seed, k))]
        outcomes = run(sub, path.parent, s.seed, seeds)
        if len(outcomes) != len(seeds):
            raise VerifyError(f"seed {s.seed}: {len(outcomes)} outcomes for {len(seeds)} "
                              f"hidden episodes")
        hidden[s.seed] = (sum(bool(o) for o in outcomes), len(seeds))
    return entry_of(sub, hashlib.sha256(raw).hexdigest(), hidden, replay)


def add_verify_args(p) -> None:
    """Arguments of ``benchmark leaderboard verify`` (``add_leaderboard_parsers(verify_cmd=)``)."""
    from resbench.args import positive_int
    p.add_argument("file", metavar="SUBMISSION.json")
    p.add_argument("--secret-file", metavar="FILE",
                   help=f"the board operator's secret (default: ${SECRET_ENV})")
    p.add_argument("--hidden-sets", type=positive_int, default=HIDDEN_SETS, metavar="K",
                   help=f"hidden sets of the protocol's eval_episodes per seed (default "
                        f"{HIDDEN_SETS}: 200 hidden episodes per seed)")
    p.add_argument("--out", required=True, metavar="verifications.json",
                   help="verification file to write or update (read by leaderboard build)")
    p.add_argument("--key", metavar="NAME",
                   help="entry name: the submission's path relative to the board's "
                        "SUBMISSIONS_DIR (default: its file name)")
    p.set_defaults(func=cmd_verify)


def cmd_verify(args) -> int:
    """Verify one submission and merge its entry into ``--out``; prints the outcome. Exit 0
    verified, 1 not verified (a script can gate on it); refusals raise ``VerifyError`` (2)."""
    from resbench.leaderboard.verifications import (VerificationEntry, load_verifications,
                                                    write_verifications)
    secret = read_secret(args.secret_file)
    out = Path(args.out)
    entries = load_verifications(out) if out.exists() else {}
    entry = verify_submission(args.file, secret, args.hidden_sets)
    key = args.key or Path(args.file).name
    entries[key] = VerificationEntry.model_validate(entry)
    write_verifications(out, entries)
    print(f"{key}: {'VERIFIED' if entry['verified'] else 'NOT verified'} — {entry['detail']}")
    print(f"verification -> {out}")
    return 0 if entry["verified"] else 1
