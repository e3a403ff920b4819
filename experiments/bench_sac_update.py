"""Cost of one residual-SAC gradient step (SB3's ``SAC.train``) per network width, side by side.

Builds the model exactly as ``ResidualSacMethod`` does (its observation and action spaces, one
torch thread), fills the replay buffer with random transitions and times ``train(gradient_steps,
batch_size)``, interleaving the variants and keeping the best of ``--repeats`` (a noisy machine).
What a block-insertion study spends on gradient steps scales with this number: a gated cell makes
≈ 2,800 of them at the default update-to-data ratio of 1, an always-on cell ≈ 5,800.

``--sb3-update`` adds, at the first width, SB3's own update — its critic (weight gradients from
the actor's loss computed and thrown away) and Adam's per-parameter loop — beside the suite's
(``ActorLossCritic``, Adam ``foreach``; the same bits, tested), so the gain is a ratio of one run.

    python experiments/bench_sac_update.py [--widths 256 128 64] [--steps 200] [--repeats 3]
                                           [--sb3-update]
"""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
import time
from pathlib import Path

import numpy as np

# SB3's own update, the reference the suite's update is tested against, lives with the tests
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "baselines"))
from sac_reference import sb3_own_update  # noqa: E402

SB3 = "SB3 update"


def build(width: int, layers: int):
    import torch

    from resbench.baselines.sac.algorithm import build_model
    from resbench.baselines.sac.config import SacConfig
    torch.set_num_threads(1)
    model = build_model(SacConfig(net_arch=(width,) * layers), 0)
    buf, rng = model.replay_buffer, np.random.default_rng(0)
    dim = model.observation_space.shape[0]
    for _ in range(2_000):
        buf.add(rng.standard_normal((1, dim)).astype(np.float32),
                rng.standard_normal((1, dim)).astype(np.float32),
                rng.uniform(-1, 1, (1, model.action_space.shape[0])).astype(np.float32),
                rng.standard_normal(1), np.zeros(1),
                [{"discount": 0.99}])
    return model


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--widths", type=int, nargs="+", default=[256, 128, 64])
    ap.add_argument("--layers", type=int, default=2, help="hidden layers (default 2)")
    ap.add_argument("--steps", type=int, default=200, help="gradient steps per timing")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--sb3-update", action="store_true",
                    help="also time SB3's own update at the first width")
    ap.add_argument("--json", help="also write the results here")
    a = ap.parse_args()
    models = {str(w): build(w, a.layers) for w in a.widths}
    if a.sb3_update:
        models[SB3] = build(a.widths[0], a.layers)

    def timed(name: str, steps: int) -> float:
        m = models[name]
        with sb3_own_update(m) if name == SB3 else contextlib.nullcontext():
            t = time.perf_counter()
            m.train(gradient_steps=steps, batch_size=m.batch_size)
            return (time.perf_counter() - t) / steps

    best = {name: float("inf") for name in models}
    for name in models:                         # warm-up: first calls allocate
        timed(name, 10)
    for _ in range(a.repeats):
        for name in models:
            best[name] = min(best[name], timed(name, a.steps))
    ref = best[str(a.widths[0])]
    print(f"| hidden layers | update | ms per gradient step | vs {a.widths[0]} |")
    print("|---|---|---:|---:|")
    for name, t in best.items():
        width, kind = (a.widths[0], "SB3's") if name == SB3 else (int(name), "the suite's")
        print(f"| {a.layers} × {width} | {kind} | {1e3 * t:.1f} | {t / ref:.2f} |")
    if a.json:
        with open(a.json, "w") as f:
            json.dump({"layers": a.layers, "batch_size": models[str(a.widths[0])].batch_size,
                       "ms_per_step": {k: 1e3 * v for k, v in best.items()}}, f, indent=1)


if __name__ == "__main__":
    main()
