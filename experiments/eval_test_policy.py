"""Score saved residual-SAC policies again with another test policy or test actor.

``SacConfig.test_policy`` (mean action or samples) and ``SacConfig.test_actor`` (the last actor,
its weight average, the best training window's) only change what is evaluated, so the policies a
sweep already trained can be scored each way without training again. For each ``ok``
residual-SAC record under the given result directories this copies the policy its run saved
(``extra.checkpoint``: ``policy.json`` + ``policy.safetensors``, or with ``--test-actor`` the
run's ``actor-<name>.safetensors``) to ``OUT/.work/<cell>``, sets ``test_policy`` /
``test_actor`` in the copy's config, and runs ``benchmark eval`` on the record's task, engine
and seed (the protocol's 50 held-out episodes), into ``OUT``, named ``<method>-<key
hash>-<test policy>[-<test actor>]``. Prints one line per policy: the record's score and the new
one.

    python experiments/eval_test_policy.py --test-policy sample --out results/sac_learner/round2_sampled \
        results/sac_learner/round2 results/sac_learner/round2_baseline
    python experiments/eval_test_policy.py --test-actor ema --out results/sac_learner/round5_ema \
        results/sac_learner/round5
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
from pathlib import Path

from resbench.baselines.sac.checkpoint import actor_file
from resbench.baselines.sac.config import TEST_ACTORS
from resbench.cli import main as benchmark
from resbench.results.records import load_record
from resbench.core.atomic import atomic_write


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("results", nargs="+", type=Path, help="result directories of sweeps")
    ap.add_argument("--test-policy", choices=["mean", "sample"],
                    help="default: the record's own")
    ap.add_argument("--test-actor", choices=list(TEST_ACTORS),
                    help="default: the record's own (policy.safetensors)")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--backend", help="only the records of this engine (run one process per "
                    "engine to use two cores)")
    a = ap.parse_args()
    if a.test_policy is None and a.test_actor is None:
        ap.error("give --test-policy, --test-actor or both")
    records = sorted(f for d in a.results for f in d.glob("*/*/*/*.json"))
    done = 0
    for path in records:
        r = load_record(path)
        checkpoint = (r.get("extra") or {}).get("checkpoint")
        if r.get("status") != "ok" or not checkpoint:
            continue
        source = Path(checkpoint)
        meta = json.loads((source / "policy.json").read_text())
        if meta.get("policy_class") != "residual-sac":
            continue
        cell = r["cell"]
        if a.backend is not None and cell["backend"] != a.backend:
            continue
        test_policy = a.test_policy or meta["config"].get("test_policy", "mean")
        variant = test_policy
        weights = source / "policy.safetensors"
        if a.test_actor is not None:
            variant += f"-{a.test_actor}"
            weights = source / actor_file(a.test_actor)
            if not weights.exists():
                sys.exit(f"{weights} is missing: the run of {path} predates test_actor; "
                         f"train it again to score its other actors")
            meta["config"]["test_actor"] = a.test_actor
        name = f"{cell['method']}-{cell['key_hash']}-{variant}"
        target = a.out / ".work" / f"{name}-seed{cell['seed']}"
        target.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(weights, target / "policy.safetensors")
        meta["config"]["test_policy"] = test_policy
        with atomic_write(target / "policy.json") as f:
            json.dump(meta, f)
        code = benchmark(["eval", cell["task"], "--policy", str(target), "--backend",
                          cell["backend"], "--seeds", str(cell["seed"]), "--name", name,
                          "--out", str(a.out)])
        if code:
            sys.exit(f"benchmark eval failed on {target} (exit {code})")
        new = load_record(next((a.out / cell["task"] / name / cell["backend"]).glob(
            f"seed{cell['seed']}-*.json")))
        overrides = json.dumps(cell.get("overrides", {}).get("method", {}))
        print(f"{cell['method']} seed {cell['seed']} {overrides}: {r['success_rate']:.2f} -> "
              f"{new['success_rate']:.2f} ({variant})", flush=True)
        done += 1
    print(f"{done} policies scored with test_policy = {a.test_policy!r}, test_actor = "
          f"{a.test_actor!r} (None: the record's own)")


if __name__ == "__main__":
    main()
