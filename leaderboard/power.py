"""How often ``leaderboard verify``'s test is wrong: false alarms on honest submissions and the
detection power against two cheats, by simulation (``resbench.leaderboard.agreement``).

A simulated submission has per seed a true success rate ``p_i``. Honest: the claim is
``k_i ~ Binomial(n, p_i)`` on the ``n`` public episodes and the re-measurement
``m_i ~ Binomial(M, p_i)`` on ``M`` hidden ones, independently — what an honest run and the
operator's re-run produce. Cheats start from the honest claim:

- ``partial``: seed 0 left honest, every other seed's claim raised to ``PARTIAL_CLAIM`` (0.9) of
  the public episodes (issue 36's cheat, which verified when only the artifact's seed was
  re-measured);
- ``plus10``: every seed's claim raised by 0.1 of the public episodes (capped at all of them).

Each rate is the share of trials that are **not** verified, with its binomial standard error.
Run ``python -m resbench.leaderboard.power --out results/leaderboard/verify_power.json``
(``--help`` for the settings); ``simulate`` is the pure function behind it.
"""

from __future__ import annotations

import argparse
import json
import math
from dataclasses import dataclass
from functools import lru_cache
from typing import Sequence

import numpy as np

from resbench.leaderboard.agreement import (ALPHA, SeedCounts, _null_pmf, _two_sided, holm)

CHEATS = ("honest", "partial", "plus10")
PARTIAL_CLAIM = 0.9
SCENARIOS: dict[str, tuple[float, ...]] = {
    # the block-insertion study's residual-variance-gate seeds (results/README.md)
    "rvg-pybullet-5": (0.46, 0.64, 0.86, 0.80, 0.50),
    "rvg-sapien-5": (0.50, 0.74, 0.54, 0.82, 1.00),
    "rvg-pybullet-3": (0.46, 0.64, 0.86),
    # issue 36's board: a true 0.13 on three seeds
    "low-3": (0.13, 0.13, 0.13),
    "half-3": (0.5, 0.5, 0.5),
    "high-3": (0.9, 0.9, 0.9),
}


@lru_cache(maxsize=200_000)
def _pmf(s: int, n: int, big_m: int) -> tuple[int, np.ndarray]:
    return _null_pmf(SeedCounts(0, min(s, n), n, s - min(s, n), big_m))


def _verified(ks: Sequence[int], ms: Sequence[int], n: int, big_m: int, alpha: float) -> bool:
    """``agreement(...).verified`` for counts ``ks``, ``ms`` (cached null laws: same result)."""
    ps, lo_t, pmf_t = [], 0, np.ones(1)
    for k, m in zip(ks, ms):
        lo, pmf = _pmf(int(k + m), n, big_m)
        ps.append(_two_sided(lo, pmf, int(k)))
        lo_t, pmf_t = lo_t + lo, np.convolve(pmf_t, pmf)
    ps.append(_two_sided(lo_t, pmf_t, int(sum(ks))))
    return not any(holm(ps, alpha))


def cheat_claims(honest: np.ndarray, n: int, cheat: str) -> np.ndarray:
    """The claimed public successes of ``cheat`` (module docstring) from the honest ones."""
    k = honest.copy()
    if cheat == "partial":
        k[1:] = max(round(PARTIAL_CLAIM * n), 0)
    elif cheat == "plus10":
        k = np.minimum(k + round(0.1 * n), n)
    elif cheat != "honest":
        raise ValueError(f"unknown cheat {cheat!r}; expected one of {', '.join(CHEATS)}")
    return k


@dataclass(frozen=True)
class Rate:
    """Share of simulated submissions that were not verified."""

    rejected: int
    trials: int

    @property
    def rate(self) -> float:
        return self.rejected / self.trials

    @property
    def stderr(self) -> float:
        p = self.rate
        return math.sqrt(p * (1 - p) / self.trials)


def simulate(rates: Sequence[float], public: int, hidden: int, trials: int,
             rng: np.random.Generator, cheat: str = "honest", alpha: float = ALPHA) -> Rate:
    """Not-verified share over ``trials`` simulated submissions (module docstring) with true
    per-seed rates ``rates``, ``public`` claimed and ``hidden`` re-measured episodes per seed."""
    p = np.asarray(rates, dtype=float)
    bad = 0
    for _ in range(trials):
        k = cheat_claims(rng.binomial(public, p), public, cheat)
        m = rng.binomial(hidden, p)
        bad += not _verified(k, m, public, hidden, alpha)
    return Rate(bad, trials)


def study(hidden_counts: Sequence[int], trials: int, seed: int, public: int = 50) -> dict:
    """Every scenario × hidden count × cheat (the command's table), from one root seed."""
    out = {"public_episodes": public, "trials": trials, "seed": seed, "alpha": ALPHA,
           "partial_claim": PARTIAL_CLAIM, "rows": []}
    for name, rates in SCENARIOS.items():
        for big_m in hidden_counts:
            for cheat in CHEATS:
                rng = np.random.default_rng(np.random.SeedSequence(
                    [seed, big_m, CHEATS.index(cheat), list(SCENARIOS).index(name)]))
                r = simulate(rates, public, big_m, trials, rng, cheat)
                out["rows"].append({"scenario": name, "rates": list(rates), "hidden": big_m,
                                    "cheat": cheat, "not_verified": r.rate,
                                    "stderr": r.stderr})
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m resbench.leaderboard.power",
                                description=__doc__.split("\n\n")[0])
    p.add_argument("--hidden", type=int, nargs="+", default=[50, 100, 200, 500],
                   help="hidden episodes per seed to try (default 50 100 200 500)")
    p.add_argument("--trials", type=int, default=2000, help="simulated submissions per cell")
    p.add_argument("--seed", type=int, default=0, help="root seed of the simulation")
    p.add_argument("--out", help="write the table as JSON here (atomically)")
    args = p.parse_args(argv)
    if args.trials < 1 or any(h < 1 for h in args.hidden):
        p.error("--trials and --hidden must be positive")
    res = study(args.hidden, args.trials, args.seed)
    for r in res["rows"]:
        print(f'{r["scenario"]:>15} M={r["hidden"]:<4} {r["cheat"]:>7}: not verified '
              f'{r["not_verified"]:.3f} ± {r["stderr"]:.3f}')
    if args.out:
        from resbench.core.atomic import atomic_write
        with atomic_write(args.out) as f:
            json.dump(res, f, indent=1)
            f.write("\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
