"""Subsets of a demonstration dataset (``dataset.Dataset``): which episodes a prior learns from.

Every rule but ``"random"`` is a pure function of the episodes' entries (success, return, id);
``"random"`` draws with the caller's generator. Ties in return are ordered by episode id.
"""

from __future__ import annotations

import difflib
from typing import Callable, Sequence

import numpy as np

from resbench.tasks.demos.dataset import Dataset


def _successful_by_return(episodes: list[dict]) -> list[int]:
    """Ids of the successful episodes in ascending (return, episode_id) order."""
    ok = [e for e in episodes if e["success"]]
    return [e["episode_id"] for e in sorted(ok, key=lambda e: (e["return"], e["episode_id"]))]


def _need(ids: list[int], n: int, how: str) -> None:
    if len(ids) < n:
        raise ValueError(f"select_episodes({how!r}, n={n}): only {len(ids)} successful "
                         f"episodes qualify; collect more or ask for fewer")


def _random(episodes, n, rng):
    ids = _successful_by_return(episodes)
    _need(ids, n, "random")
    if rng is None:
        raise ValueError("select_episodes('random', ...) needs rng (a numpy Generator)")
    return rng.choice(sorted(ids), size=n, replace=False).tolist()


def _highest(episodes, n, rng):
    ids = _successful_by_return(episodes)
    _need(ids, n, "highest")
    return ids[len(ids) - n:]


def _middle(episodes, n, rng):
    ids = _successful_by_return(episodes)
    _need(ids, n, "middle")
    start = (len(ids) - n) // 2
    return ids[start:start + n]


def _lowest(episodes, n, rng):
    ids = _successful_by_return(episodes)
    _need(ids, n, "lowest")
    return ids[:n]


_SELECTORS: dict[str, Callable[[list[dict], int, np.random.Generator | None], list[int]]] = {
    "random": _random, "highest": _highest, "middle": _middle, "lowest": _lowest}
_WHOLE: dict[str, Callable[[list[dict]], list[int]]] = {
    "all": lambda eps: [e["episode_id"] for e in eps],
    "successful": lambda eps: [e["episode_id"] for e in eps if e["success"]]}
SELECTIONS = tuple(_WHOLE) + tuple(_SELECTORS)
"""The subset rules of ``select_episodes``."""


def select_episodes(dataset: Dataset | Sequence[dict], how: str, n: int | None = None,
                    rng: np.random.Generator | None = None) -> list[int]:
    """Episode ids of a subset of ``dataset`` (a ``Dataset`` or its ``episodes`` entries),
    ascending.

    - ``"all"``: every episode; ``"successful"``: every successful one (``n`` must be None);
    - ``"random"``: ``n`` successful episodes drawn uniformly without replacement with ``rng``;
    - ``"highest"`` / ``"lowest"``: the ``n`` successful episodes of highest / lowest return;
    - ``"middle"``: the ``n`` successful episodes around the median return: with the m
      successful ones sorted by return, positions ``(m − n) // 2 .. (m − n) // 2 + n − 1``.

    Ties in return are ordered by episode id (the earlier ranks lower). ``ValueError`` if fewer
    than ``n`` episodes qualify or ``how`` is unknown.
    """
    episodes = dataset.episodes if isinstance(dataset, Dataset) else list(dataset)
    if how in _WHOLE:
        if n is not None:
            raise ValueError(f"select_episodes({how!r}) takes every qualifying episode; pass "
                             f"n=None (for n of them use 'random', 'highest', 'middle' or "
                             f"'lowest')")
        return sorted(_WHOLE[how](episodes))
    if how not in _SELECTORS:
        close = difflib.get_close_matches(str(how), SELECTIONS, n=2)
        hint = f" Did you mean {' or '.join(map(repr, close))}?" if close else ""
        raise ValueError(f"unknown selection {how!r}.{hint} Valid: {', '.join(SELECTIONS)}.")
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"select_episodes({how!r}) needs n ≥ 1, got {n!r}")
    return sorted(int(i) for i in _SELECTORS[how](episodes, int(n), rng))
