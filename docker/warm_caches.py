"""Fill ``$RESBENCH_CACHE`` at image build time with everything a run reads from it.

For every task in ``resbench.tasks.registry`` and every registered method, the cell a plain
``benchmark run TASK METHOD`` would resolve (default task, method and protocol configs, root seed
0) is built the way the runner builds it, so the cache keys are the runner's by construction:

- assets: one env per engine the task supports (``resbench.runner.make_env_factory``), reset once,
  which builds the task's robot files under ``$RESBENCH_CACHE/assets`` (``Task.build``);
- the arm controller's compiled kernels (``resbench.tasks.control.kernels.warm_up``), into
  ``NUMBA_CACHE_DIR`` (the installed package's own folder is not writable by the image's user);
- demonstrations (the ProMP's inputs): every ``DemoConfig`` found in the method's config, through
  ``resbench.datasets.demos_for`` (``$RESBENCH_CACHE/demos``). The ProMP itself is refitted from
  them in every run (milliseconds), so the demonstrations are its whole cache.

Runs with other task configs (``--set task.FIELD=...``) key other entries; they are built on first
use and need a writable cache.

    python docker/warm_caches.py            # all registered tasks
    python docker/warm_caches.py block-insertion
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time
from collections.abc import Iterator


def demo_configs(config: object) -> Iterator[object]:
    """Every ``DemoConfig`` inside a (nested) config dataclass."""
    from resbench.baselines.priors.nominal import DemoConfig

    if isinstance(config, DemoConfig):
        yield config
    elif dataclasses.is_dataclass(config):
        for f in dataclasses.fields(config):
            yield from demo_configs(getattr(config, f.name))


def warm(task_ids: list[str]) -> int:
    """Build the caches of ``task_ids`` (all registered tasks when empty); return how many
    entries (an asset set per task config and engine, a demonstration set) are now ready."""
    from resbench.baselines.methods import methods
    from resbench.cell import Cell, resolve_cell
    from resbench.datasets import demos_for
    from resbench.results.hashing import short_hash
    from resbench.runner import build_method, build_task_config, make_env_factory
    from resbench.tasks.registry import registry, resolve

    from resbench.tasks.control.kernels import warm_up

    t0 = time.perf_counter()
    warm_up()   # the arm's compiled 1 kHz kernels, into NUMBA_CACHE_DIR
    print(f"compiled kernels ready ({time.perf_counter() - t0:.1f} s)", flush=True)
    specs = [resolve(t) for t in task_ids] or list(registry.values())
    done: set[tuple] = set()
    for spec in specs:
        for mspec in methods.values():
            for engine in spec.engines:
                cell = Cell(task=spec.id, method=mspec.name, backend=engine, seed=0,
                            train_episodes=1 if mspec.learns else 0)
                rc = resolve_cell(cell)
                _, task_cfg = build_task_config(rc)
                cfg_hash = short_hash(rc.task["config"])
                key = ("assets", spec.id, engine, cfg_hash)
                if key not in done:
                    t0 = time.perf_counter()
                    env = make_env_factory(rc)()
                    try:
                        env.reset(seed=0)
                    finally:
                        env.close()
                    done.add(key)
                    print(f"{spec.id} on {engine}: assets built "
                          f"({time.perf_counter() - t0:.1f} s)", flush=True)
                for dc in demo_configs(build_method(rc).config):
                    key = ("demos", spec.id, dc.n, dc.seed, cfg_hash)
                    if key in done:
                        continue
                    t0 = time.perf_counter()
                    demos = demos_for(spec, task_cfg, dc.n, dc.seed)
                    done.add(key)
                    print(f"{spec.id}: demonstrations n={dc.n} seed={dc.seed} {demos.shape} "
                          f"for {mspec.name} ({time.perf_counter() - t0:.1f} s)", flush=True)
    return len(done)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("tasks", nargs="*", help="task ids or aliases (default: every registered task)")
    args = p.parse_args(argv)
    if not os.environ.get("RESBENCH_CACHE"):
        print("warm_caches: RESBENCH_CACHE is not set; the image's runs read their caches from "
              "it (set it, e.g. RESBENCH_CACHE=/opt/resbench-cache)", file=sys.stderr)
        return 2
    n = warm(args.tasks)
    print(f"warm_caches: {n} cache entries ready under {os.environ['RESBENCH_CACHE']}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
