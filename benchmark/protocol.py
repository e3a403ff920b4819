"""The evaluation protocol: how every method is scored, the same way, on the same episodes.

Protocol ``resbench-eval/1``
----------------------------
- **Held-out evaluation set.** Per (task, root seed ``s``) the evaluation set is the
  ``eval_episodes`` (default 50) reset seeds ``episode_seed(EVAL, s, i)``, i = 0, 1, ...; it
  depends on nothing else — not on the method, its config or its training — so every method of a
  (task, seed) is scored on the very same start states. A record lists the reset seed of each of
  its episodes, so anyone can check that two methods saw the same episodes.
- **Disjoint streams by construction.** A reset seed is the integer
  ``stream · 2⁵⁶ + s · 2²⁴ + i`` with ``stream`` 0 for training, 1 for evaluation (2 is reserved
  for the leaderboard's hidden seeds), ``0 ≤ s < 2³²`` and ``0 ≤ i < 2²⁴``: two different
  (stream, s, i) give two different integers, so no training episode is ever an evaluation
  episode (not merely unlikely to be one).
- **Score.** A method trains for its budget (``train_episodes`` training episodes, reset from the
  training stream; 0 for fixed methods such as ``promp``), then its final policy runs once on every
  episode of the evaluation set. The policy is reproducible: a deterministic one, or a
  stochastic one whose draws come from a generator seeded by the policy and the episode (the
  residual-SAC methods' sampled test actions), so an episode's outcome depends on its reset
  seed alone. Its score for the seed is the success rate on that set. The runner, not the
  method, runs this final evaluation, so no method can be scored differently.
- **Learning curve.** Learners are also evaluated at ``train_episodes`` = 0, K, 2K, ... below
  their budget (K = ``curve_every``, default 10) on the **first** ``curve_episodes`` (default 10)
  episodes of the evaluation set — a fixed subset, the same at every point and for every method;
  the curve's last point, at the budget, is the full evaluation set (the score). Curve points
  are for plots; tables score the final point only.

Changing any protocol field changes every record's key hash, and tables refuse to put records of
two protocols in one row.
"""

from __future__ import annotations

from dataclasses import dataclass

PROTOCOL_NAME = "resbench-eval"
PROTOCOL_VERSION = 1
"""Bump when the meaning of a protocol field or of the seed construction changes."""

TRAIN, EVAL, HIDDEN = 0, 1, 2
"""Seed streams: training resets, the public held-out set, the leaderboard's hidden set."""
ROOT_SEED_LIMIT = 2 ** 32
"""Root seeds are integers in [0, 2³²)."""
INDEX_LIMIT = 2 ** 24
"""At most 2²⁴ episodes per stream and root seed."""


class ProtocolError(ValueError):
    """A protocol setting or a seed is out of range."""


def episode_seed(stream: int, root_seed: int, index: int) -> int:
    """The reset seed of episode ``index`` of ``stream`` for ``root_seed`` (module docstring).

    >>> episode_seed(EVAL, 3, 2) == 1 * 2**56 + 3 * 2**24 + 2
    True
    """
    if stream not in (TRAIN, EVAL, HIDDEN):
        raise ProtocolError(f"seed stream {stream!r} is not one of TRAIN=0, EVAL=1, HIDDEN=2")
    check_root_seed(root_seed)
    if isinstance(index, bool) or not isinstance(index, int) or not 0 <= index < INDEX_LIMIT:
        raise ProtocolError(f"episode index {index!r} must be an integer in [0, {INDEX_LIMIT})")
    return stream * 2 ** 56 + root_seed * INDEX_LIMIT + index


def check_root_seed(seed: object) -> int:
    """``seed`` if it is an integer in [0, 2³²), else ``ProtocolError`` saying so."""
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed < ROOT_SEED_LIMIT:
        raise ProtocolError(f"seed {seed!r} must be an integer in [0, {ROOT_SEED_LIMIT})")
    return seed


@dataclass(frozen=True)
class Protocol:
    """The evaluation protocol's settings (``--set protocol.FIELD=VALUE``); all are part of a
    record's key hash."""

    eval_episodes: int = 50
    """Episodes of the held-out evaluation set per (task, seed): the score's denominator."""
    curve_every: int = 10
    """A learner's curve has a point every this many training episodes (K)."""
    curve_episodes: int = 10
    """Curve points below the budget use the first this many episodes of the evaluation set."""

    def __post_init__(self) -> None:
        for name in ("eval_episodes", "curve_every", "curve_episodes"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or not 1 <= v < INDEX_LIMIT:
                raise ProtocolError(f"protocol.{name} = {v!r}: must be an integer >= 1")
        if self.curve_episodes > self.eval_episodes:
            raise ProtocolError(
                f"protocol.curve_episodes = {self.curve_episodes} must be <= protocol."
                f"eval_episodes = {self.eval_episodes} (the curve uses a subset of the set)")

    @property
    def name(self) -> str:
        """``resbench-eval/<version>``."""
        return f"{PROTOCOL_NAME}/{PROTOCOL_VERSION}"

    def to_dict(self) -> dict:
        """The protocol as stored in records (its name and version included)."""
        return {"name": self.name, "version": PROTOCOL_VERSION,
                "eval_episodes": self.eval_episodes, "curve_every": self.curve_every,
                "curve_episodes": self.curve_episodes}

    def eval_seeds(self, root_seed: int) -> list[int]:
        """The held-out evaluation set's reset seeds for ``root_seed``."""
        return [episode_seed(EVAL, root_seed, i) for i in range(self.eval_episodes)]

    def hidden_seeds(self, hidden_root: int) -> list[int]:
        """A hidden evaluation set (the leaderboard's): ``eval_episodes`` seeds of the HIDDEN
        stream for a root that only the board operator can derive (``resbench.leaderboard``)."""
        return [episode_seed(HIDDEN, hidden_root, i) for i in range(self.eval_episodes)]

    def curve_seeds(self, root_seed: int) -> list[int]:
        """The fixed subset the curve points below the budget use (first ``curve_episodes``)."""
        return self.eval_seeds(root_seed)[:self.curve_episodes]

    @staticmethod
    def train_seeds(root_seed: int, n: int) -> list[int]:
        """Reset seeds of the first ``n`` training episodes."""
        return [episode_seed(TRAIN, root_seed, i) for i in range(n)]

    def curve_budgets(self, train_episodes: int) -> list[int]:
        """Training-episode counts at which a learner's curve is evaluated on the subset:
        0, K, 2K, ... strictly below ``train_episodes`` (the budget itself gets the full set)."""
        return list(range(0, train_episodes, self.curve_every))

