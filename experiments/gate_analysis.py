"""Where the distance and variance gates open on block insertion, and what the tracking error is
there: measured on ProMP-only rollouts (the state distribution a residual starts from).

The gates are the methods' own (``resbench.baselines.residual.gates.make_gate`` with the default
``SacConfig``: distance ``‖p_tip − hole mouth‖ ≤ 5 cm`` on the **observed** tip, variance
``∃ i: σ_i(phase) ≤ 3 mm`` on the ProMP's position std at the action's phase). Per engine, over
the protocol's evaluation episodes of root seed 0 (``--episodes``, default 20), ProMP only:

- share of policy steps at which each gate is open, and how often the two agree;
- the phase (t / (T − 1)) at which each gate first opens;
- at that step: the lateral (xy) tracking error between the ProMP's set-point and the observed
  tip, the tip's lateral distance to the hole's axis, and its height above the mouth;
- the same errors averaged over the open steps.

With ``--policy DIR`` (a trained residual policy's folder, ``policy.json`` +
``policy.safetensors``, as for ``benchmark eval --policy``) the rollouts are that policy's
instead of the ProMP's; the gates are still evaluated as above (where they would open), and the
tracking error is then the distance to the **nominal** (ProMP) set-point, the lag the residual
has to remove: e.g. how far off the hole's axis a trained always-on residual brings the block by
the phase at which the gates open.

    python experiments/gate_analysis.py [--engines pybullet sapien] [--episodes 20] [--json FILE]
    python experiments/gate_analysis.py --engines sapien --policy results/studies/block-insertion/.work/<cell>
"""

from __future__ import annotations

import argparse
import json

import numpy as np


def analyse(engine: str, episodes: int, policy_dir: str | None = None) -> dict:
    from resbench.baselines.base import RunContext
    from resbench.baselines.priors.nominal import NominalPolicy, fit_promp
    from resbench.baselines.residual.gates import make_gate
    from resbench.baselines.sac.config import SacConfig
    from resbench.cell import Cell, resolve_cell
    from resbench.datasets import demos_for
    from resbench.runner import build_task_config, make_env_factory

    cell = Cell(task="block-insertion-v1", method="residual-variance-gate", backend=engine,
                seed=0, train_episodes=1)
    rc = resolve_cell(cell)
    spec, task_cfg = build_task_config(rc)
    env = make_env_factory(rc)()
    T = env.task.max_episode_steps
    ctx = RunContext(make_env=lambda: env, demos=lambda n, s: demos_for(spec, task_cfg, n, s),
                     seed=0, train_episodes=1, train_seeds=[], curve_budgets=[],
                     curve_seeds=[], max_episode_steps=T)
    c = SacConfig()
    promp = fit_promp(ctx, c.demos, c.promp)
    gates = {g: make_gate(g, promp, T, radius=c.gate_radius, eps=c.gate_eps)
             for g in ("distance", "variance")}
    from resbench.baselines.residual.gates import GateInput
    nominal = NominalPolicy(promp, T)
    act = nominal
    if policy_dir is not None:
        from pathlib import Path
        from resbench.baselines.sac.checkpoint import load_policy
        act, _ = load_policy(Path(policy_dir), ctx.demos, T)
    seeds = rc.protocol_obj.eval_seeds(0)[:episodes]
    opens = {g: [] for g in gates}
    first = {g: [] for g in gates}
    at_open = {g: [] for g in gates}
    successes = 0
    try:
        for seed in seeds:
            obs, _ = env.reset(seed=seed)
            rows = []
            for t in range(T):
                nom = nominal(obs, t)
                a = act(obs, t)
                inp = GateInput(step=t, phase=min(t / (T - 1), 1.0), position=obs[:3])
                beta = {g: gates[g](inp) for g in gates}
                tip = np.asarray(obs[:3], dtype=float)
                rows.append((beta, float(np.linalg.norm(nom[:2] - tip[:2])),
                             float(np.linalg.norm(tip[:2])), float(tip[2])))
                obs, _, term, trunc, info = env.step(a)
                if term or trunc:
                    break
            successes += int(bool(info["success"]))
            for g in gates:
                b = np.array([r[0][g] for r in rows])
                opens[g].append(b)
                if b.any():
                    i = int(np.argmax(b))
                    first[g].append((i / (T - 1),) + rows[i][1:])
                    at_open[g].extend(r[1:] for r, o in zip(rows, b) if o)
    finally:
        env.close()
    out = {"engine": engine, "episodes": len(seeds), "policy": policy_dir,
           "promp_success" if policy_dir is None else "success": successes / len(seeds)}
    both = np.concatenate(opens["distance"]) == np.concatenate(opens["variance"])
    out["agreement"] = float(both.mean())
    for g in gates:
        f = np.array(first[g]) if first[g] else np.full((1, 4), np.nan)
        o = np.array(at_open[g]) if at_open[g] else np.full((1, 3), np.nan)
        out[g] = {"share_open": float(np.concatenate(opens[g]).mean()),
                  "episodes_opened": len(first[g]),
                  "first_phase": float(np.mean(f[:, 0])),
                  "first_phase_range": [float(np.min(f[:, 0])), float(np.max(f[:, 0]))],
                  "first_tracking_mm": 1e3 * float(np.mean(f[:, 1])),
                  "first_lateral_mm": 1e3 * float(np.mean(f[:, 2])),
                  "first_height_mm": 1e3 * float(np.mean(f[:, 3])),
                  "open_tracking_mm": 1e3 * float(np.mean(o[:, 0])),
                  "open_lateral_mm": 1e3 * float(np.mean(o[:, 1]))}
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--engines", nargs="+", default=["pybullet", "sapien"])
    ap.add_argument("--episodes", type=int, default=20)
    ap.add_argument("--json", help="write the results here")
    ap.add_argument("--policy", help="roll out this trained residual policy (its folder) instead "
                                     "of the ProMP")
    a = ap.parse_args(argv)
    res = [analyse(e, a.episodes, a.policy) for e in a.engines]
    print("| engine | gate | share of steps open | first opens at phase (range) | at first "
          "opening: tracking error / lateral to axis / height above mouth (mm) | while open: "
          "tracking / lateral (mm) |")
    print("|---|---|---:|---:|---:|---:|")
    for r in res:
        for g in ("distance", "variance"):
            x = r[g]
            print(f"| {r['engine']} | {g} | {x['share_open']:.0%} | {x['first_phase']:.2f} "
                  f"({x['first_phase_range'][0]:.2f}–{x['first_phase_range'][1]:.2f}) | "
                  f"{x['first_tracking_mm']:.1f} / {x['first_lateral_mm']:.1f} / "
                  f"{x['first_height_mm']:.1f} | {x['open_tracking_mm']:.1f} / "
                  f"{x['open_lateral_mm']:.1f} |")
        who, key = ("ProMP-only", "promp_success") if a.policy is None else ("the policy's",
                                                                             "success")
        print(f"| {r['engine']} | (both) | gates agree on {r['agreement']:.0%} of steps; "
              f"{who} success {r[key]:.0%} | | | |")
    if a.json:
        from resbench.core.atomic import atomic_write
        with atomic_write(a.json) as f:   # the same JSON as before (NaN where a gate never opens)
            json.dump(res, f, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
