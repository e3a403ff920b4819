"""Observation noise on an object's observed position: a perturbation of the robustness study
(``resbench.studies.perturbations``), off (std 0) in every task's default config.

The noise is zero-mean Gaussian, independent per axis and per observation (white, as a pose
tracker's jitter; no bias that persists over the episode): the observed position is
``p + n``, ``n ~ N(0, std² I₃)``. It is drawn from a generator **spawned** from the episode's
seeded generator at reset (``numpy.random.Generator.spawn``: a child of the generator's
``SeedSequence``), so

- the same reset seed gives the same noise, whatever ran before (reproducible);
- spawning consumes no draw of the episode's own generator: the episode's layout and every
  other draw are the ones the noise-free config makes;
- at std 0 nothing is spawned or drawn at all: the task runs bit for bit as without the field.

Only what the policy observes is noisy; success, metrics and reward read the true state.
"""

from __future__ import annotations

import math

import numpy as np


def check_noise_std(name: str, std: float) -> None:
    """``ValueError`` unless ``std`` (a config field ``name``, metres) is finite and >= 0."""
    if isinstance(std, bool) or not isinstance(std, (int, float)) or not math.isfinite(std) \
            or std < 0:
        raise ValueError(f"{name} = {std!r} must be a finite number >= 0 (the std of the "
                         f"observed position's noise, m; 0 = no noise)")


class PositionNoise:
    """White Gaussian noise of ``std`` (m) per axis on an observed 3-D position; call
    ``start(rng)`` at every reset with the episode's generator, then ``apply(p)`` at every
    observation."""

    def __init__(self, std: float):
        check_noise_std("std", std)
        self.std = float(std)
        self._rng: np.random.Generator | None = None

    def start(self, rng: np.random.Generator) -> None:
        """A fresh noise stream for the episode, spawned from its generator ``rng`` (nothing
        at std 0). ``ValueError`` if ``rng`` was not made from a ``SeedSequence`` (gymnasium's
        and ``np.random.default_rng``'s generators are)."""
        if self.std == 0:
            self._rng = None
            return
        try:
            self._rng = rng.spawn(1)[0]
        except (TypeError, ValueError) as e:
            raise ValueError(f"observation noise needs the episode's generator to come from a "
                             f"SeedSequence (np.random.default_rng(seed)), to spawn its stream "
                             f"from it: {e}") from None

    def apply(self, p: np.ndarray) -> np.ndarray:
        """``p`` (3,) as observed: ``p + n``; ``p`` itself at std 0. ``RuntimeError`` if the
        noise is on and ``start`` was not called for the episode."""
        if self.std == 0:
            return p
        if self._rng is None:
            raise RuntimeError("PositionNoise.apply before start(rng): call start with the "
                               "episode's generator in initialize_episode")
        return p + self._rng.normal(0.0, self.std, size=3)
