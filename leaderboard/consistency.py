"""Checks across the fields of a submission, which no single field can make.

``consistency_problems(sub)`` lists ``(json_path, message)`` for: a protocol other than the
suite's; summary fields (``task``, ``protocol``, ``backend``) that disagree with ``spec``; a
``task.spec_hash`` that is not the hash of ``spec``; per seed, a budget other than the spec's,
episodes that are not exactly the protocol's evaluation set for that seed
(``Protocol.eval_seeds``), a success rate that does not follow from the episodes, and a curve
that does not increase or does not end at the score; seeds listed twice.
``schema.Submission`` runs it after its fields validate.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from resbench.protocol import PROTOCOL_NAME, PROTOCOL_VERSION, Protocol, ProtocolError
from resbench.results.hashing import short_hash

if TYPE_CHECKING:
    from resbench.leaderboard.schema import ResolvedSpec, SeedResult, Submission

SUCCESS_TOL = 1e-9
"""A success rate must equal its episodes' mean to this tolerance."""


def spec_hash(spec: ResolvedSpec) -> str:
    """The hash records use for their resolved spec."""
    return short_hash(spec.model_dump(mode="json", by_alias=True))


def consistency_problems(sub: Submission) -> list[tuple[str, str]]:
    """``(json_path, message)`` for each disagreement between fields (module docstring)."""
    out: list[tuple[str, str]] = []
    spec = sub.spec
    current = f"{PROTOCOL_NAME}/{PROTOCOL_VERSION}"
    if sub.protocol.name != current or sub.protocol.version != PROTOCOL_VERSION:
        out.append(("protocol.name", f"protocol {sub.protocol.name!r} version "
                    f"{sub.protocol.version}: this suite scores {current!r} only"))
    for field in ("name", "version", "eval_episodes"):
        if getattr(sub.protocol, field) != getattr(spec.protocol, field):
            out.append((f"protocol.{field}", f"{getattr(sub.protocol, field)!r} differs from "
                        f"spec.protocol.{field} = {getattr(spec.protocol, field)!r}"))
    if sub.task.id != spec.task.id or sub.task.version != spec.task.version:
        out.append(("task.id", f"task {sub.task.id} v{sub.task.version} differs from the spec's "
                    f"{spec.task.id} v{spec.task.version}"))
    actual = spec_hash(spec)
    if sub.task.spec_hash != actual:
        out.append(("task.spec_hash", f"{sub.task.spec_hash} is not the hash of spec ({actual}): "
                    f"the spec was edited or belongs to other records"))
    if sub.backend.name != spec.backend:
        out.append(("backend.name", f"{sub.backend.name!r} differs from spec.backend "
                    f"{spec.backend!r}"))
    try:
        protocol = Protocol(eval_episodes=spec.protocol.eval_episodes,
                            curve_every=spec.protocol.curve_every,
                            curve_episodes=spec.protocol.curve_episodes)
    except ProtocolError as e:
        out.append(("spec.protocol", str(e)))
        return out
    seen: dict[int, int] = {}
    for i, s in enumerate(sub.seeds):
        where = f"seeds[{i}]"
        if s.seed in seen:
            out.append((f"{where}.seed", f"seed {s.seed} is listed twice (also "
                        f"seeds[{seen[s.seed]}])"))
        seen.setdefault(s.seed, i)
        out.extend(_seed_problems(where, s, protocol, spec.train_episodes))
    return out


def _seed_problems(where: str, s: SeedResult, protocol: Protocol,
                   budget: int) -> list[tuple[str, str]]:
    out = []
    if s.train_episodes != budget:
        out.append((f"{where}.train_episodes", f"{s.train_episodes} differs from the spec's "
                    f"budget {budget}"))
    expected = protocol.eval_seeds(s.seed)
    if len(s.episodes) != len(expected):
        out.append((f"{where}.episodes", f"{len(s.episodes)} episodes; the protocol's evaluation "
                    f"set of seed {s.seed} has {len(expected)}"))
    else:
        for j, (e, want) in enumerate(zip(s.episodes, expected)):
            if e.seed != want:
                out.append((f"{where}.episodes[{j}].seed", f"{e.seed} is not episode {j} of the "
                            f"evaluation set of seed {s.seed} ({want})"))
                break
    wins = sum(e.success for e in s.episodes)
    rate = wins / len(s.episodes)
    if abs(rate - s.success_rate) > SUCCESS_TOL:
        out.append((f"{where}.success_rate", f"{s.success_rate} but {wins} of {len(s.episodes)} "
                    f"episodes succeeded ({rate:.6g})"))
    xs = [c.train_episodes for c in s.curve]
    if any(b <= a for a, b in zip(xs, xs[1:])):
        out.append((f"{where}.curve", "train_episodes must increase along the curve"))
    last = s.curve[-1]
    n = len(s.curve) - 1
    if last.train_episodes != s.train_episodes or last.eval_episodes != len(s.episodes) or \
            abs(last.success_rate - s.success_rate) > SUCCESS_TOL:
        out.append((f"{where}.curve[{n}]", "the curve's last point must be the score: the full "
                    "evaluation set at the training budget, with the seed's success rate"))
    for k, c in enumerate(s.curve[:-1]):
        if c.eval_episodes != protocol.curve_episodes or c.train_episodes >= s.train_episodes:
            out.append((f"{where}.curve[{k}]", f"a point below the budget is evaluated on the "
                        f"protocol's {protocol.curve_episodes} curve episodes at fewer than "
                        f"{s.train_episodes} training episodes"))
            break
    return out
