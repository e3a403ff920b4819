"""Cost of one residual-SAC gradient step (SB3's ``SAC.train``) per network width, side by side.

Builds the model exactly as ``ResidualSacMethod`` does (its observation and action spaces, one
torch thread), fills the replay buffer with random transitions and times ``train(gradient_steps,
batch_size)``, interleaving the widths and keeping the best of ``--repeats`` (a noisy machine).
What a block-insertion study spends on gradient steps scales with this number: a gated cell makes
≈ 5,600 of them at the default update-to-data ratio of 2, an always-on cell ≈ 11,600.

    python scripts/bench_sac_update.py [--widths 256 128 64] [--steps 200] [--repeats 3]
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np


def build(width: int, layers: int):
    import torch

    from resbench.baselines.sac import ResidualSacMethod, SacConfig
    torch.set_num_threads(1)
    model = ResidualSacMethod(SacConfig(net_arch=(width,) * layers))._build_model(0)
    buf, rng = model.replay_buffer, np.random.default_rng(0)
    dim = model.observation_space.shape[0]
    for _ in range(2_000):
        buf.add(rng.standard_normal((1, dim)).astype(np.float32),
                rng.standard_normal((1, dim)).astype(np.float32),
                rng.uniform(-1, 1, (1, 6)).astype(np.float32), rng.standard_normal(1), np.zeros(1),
                [{"discount": 0.99}])
    return model


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--widths", type=int, nargs="+", default=[256, 128, 64])
    ap.add_argument("--layers", type=int, default=2, help="hidden layers (default 2)")
    ap.add_argument("--steps", type=int, default=200, help="gradient steps per timing")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--json", help="also write the results here")
    a = ap.parse_args()
    models = {w: build(w, a.layers) for w in a.widths}
    best = {w: float("inf") for w in a.widths}
    for w, m in models.items():                 # warm-up: first calls allocate
        m.train(gradient_steps=10, batch_size=m.batch_size)
    for _ in range(a.repeats):
        for w, m in models.items():
            t = time.perf_counter()
            m.train(gradient_steps=a.steps, batch_size=m.batch_size)
            best[w] = min(best[w], (time.perf_counter() - t) / a.steps)
    ref = best[a.widths[0]]
    print(f"| hidden layers | ms per gradient step | vs {a.widths[0]} |")
    print("|---|---:|---:|")
    for w in a.widths:
        print(f"| {a.layers} × {w} | {1e3 * best[w]:.1f} | {best[w] / ref:.2f} |")
    if a.json:
        with open(a.json, "w") as f:
            json.dump({"layers": a.layers, "batch_size": models[a.widths[0]].batch_size,
                       "ms_per_step": {str(w): 1e3 * best[w] for w in a.widths}}, f, indent=1)


if __name__ == "__main__":
    main()
