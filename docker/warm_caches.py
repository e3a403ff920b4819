"""Fill ``$RESBENCH_CACHE`` at image build time with everything a run reads from it.

For every task in ``resbench.tasks.registry`` and every registered method, the cell a plain
``benchmark run TASK METHOD`` would resolve (default task, method and protocol configs, root seed
0) is built the way the runner builds it, so the cache keys are the runner's by construction:

- assets: one env per engine the task supports (``resbench.runner.make_env_factory``), reset once,
  which builds the task's robot files under ``$RESBENCH_CACHE/assets`` (``Task.build``);
- the arm controller's compiled kernels (``resbench.tasks.control.kernels.warm_up``), into
  ``NUMBA_CACHE_DIR`` (the installed package's own folder is not writable by the image's user);
- demonstrations (the ProMP's inputs): every ``DemoConfig`` found in the method's config, through
  ``resbench.datasets.demos_for`` (``$RESBENCH_CACHE/demos``), for the tasks that have a
  demonstrator (``demos_entry_point``; the hand tasks' priors learn from teacher datasets of the
  run's own seed, collected on first use). The ProMP itself is refitted from them in every run
  (milliseconds), so the demonstrations are its whole cache.

Every run also replays a short fingerprint of itself (``resbench.results.fingerprint``) from a
cache of its code's own, ``$RESBENCH_CACHE/fingerprint-<source hash>``; the image's code is
fixed, so the same entries are built there too, by this script run again with ``RESBENCH_CACHE``
pointed at that folder (a fresh process: nothing memoised in this one can skip an entry). Without
it every run in the image rebuilt the robot files and demonstrations there (measured with
``podman diff``, docker/build_and_check.sh). ``--no-fingerprint`` builds the first cache only.

``--plan`` resolves every entry and loads every entry point it would call, builds no env, compiles
no kernel and collects no demonstration (resolving a cell derives the robots' files, as any
resolution does), and prints the plan: what a new task or method would make the image's build do
(tested, with no ``git`` on PATH as in the image).

Runs with other task configs (``--set task.FIELD=...``) key other entries; they are built on first
use and need a writable cache.

    python docker/warm_caches.py            # all registered tasks
    python docker/warm_caches.py block-insertion
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import subprocess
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


def warm(task_ids: list[str], plan_only: bool = False) -> list[tuple]:
    """Build the caches of ``task_ids`` (all registered tasks when empty); return the entries
    (an asset set per task config and engine, a demonstration set) now ready — or, with
    ``plan_only``, those it would build, each cell resolved and each entry point it would call
    loaded, no env built and no demonstration collected."""
    from resbench.baselines.methods import load_method_class, methods
    from resbench.core.entry_points import load_entry_point
    from resbench.cell import Cell, resolve_cell
    from resbench.datasets import demos_for
    from resbench.results.hashing import short_hash
    from resbench.runner import build_method, build_task_config, make_env_factory
    from resbench.tasks.registry import registry, resolve

    from resbench.tasks.control.kernels import warm_up

    t0 = time.perf_counter()
    if not plan_only:
        warm_up()   # the arm's compiled 1 kHz kernels, into NUMBA_CACHE_DIR
        print(f"compiled kernels ready ({time.perf_counter() - t0:.1f} s)", flush=True)
    specs = [resolve(t) for t in task_ids] or list(registry.values())
    done: dict[tuple, None] = {}
    for spec in specs:
        for mspec in methods.values():
            for engine in spec.engines:
                cell = Cell(task=spec.id, method=mspec.name, backend=engine, seed=0,
                            train_episodes=1 if mspec.learns else 0)
                rc = resolve_cell(cell)
                load_method_class(rc.method["entry_point"])
                _, task_cfg = build_task_config(rc)
                cfg_hash = short_hash(rc.task["config"])
                key = ("assets", spec.id, engine, cfg_hash)
                if key not in done:
                    t0 = time.perf_counter()
                    factory = make_env_factory(rc)
                    load_entry_point(factory.entry_point)
                    if not plan_only:
                        env = factory()
                        try:
                            env.reset(seed=0)
                        finally:
                            env.close()
                        print(f"{spec.id} on {engine}: assets built "
                              f"({time.perf_counter() - t0:.1f} s)", flush=True)
                    done[key] = None
                if not spec.demos_entry_point:
                    continue                    # no demonstrator: nothing for a ProMP to cache
                for dc in demo_configs(build_method(rc).config):
                    key = ("demos", spec.id, dc.n, dc.seed, cfg_hash)
                    if key in done:
                        continue
                    t0 = time.perf_counter()
                    load_entry_point(spec.demos_entry_point)
                    if not plan_only:
                        demos = demos_for(spec, task_cfg, dc.n, dc.seed)
                        print(f"{spec.id}: demonstrations n={dc.n} seed={dc.seed} "
                              f"{demos.shape} for {mspec.name} "
                              f"({time.perf_counter() - t0:.1f} s)", flush=True)
                    done[key] = None
    return list(done)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("tasks", nargs="*", help="task ids or aliases (default: every registered task)")
    p.add_argument("--plan", action="store_true",
                   help="resolve and load everything, build nothing, print the entries")
    p.add_argument("--no-fingerprint", action="store_true",
                   help="skip the second pass into the runs' fingerprint cache")
    args = p.parse_args(argv)
    if args.plan:
        for entry in warm(args.tasks, plan_only=True):
            print(" ".join(map(str, entry)))
        return 0
    if not os.environ.get("RESBENCH_CACHE"):
        print("warm_caches: RESBENCH_CACHE is not set; the image's runs read their caches from "
              "it (set it, e.g. RESBENCH_CACHE=/opt/resbench-cache)", file=sys.stderr)
        return 2
    n = len(warm(args.tasks))
    print(f"warm_caches: {n} cache entries ready under {os.environ['RESBENCH_CACHE']}")
    if args.no_fingerprint:
        return 0
    return subprocess.run(
        [sys.executable, os.path.abspath(__file__), *args.tasks, "--no-fingerprint"],
        env={**os.environ, "RESBENCH_CACHE": fingerprint_cache()}).returncode


def fingerprint_cache() -> str:
    """The folder the runs' fingerprints read their caches from under this ``RESBENCH_CACHE``
    (taken from ``resbench.results.fingerprint`` itself, so it is that module's by
    construction)."""
    from resbench.results.fingerprint import _own_cache

    with _own_cache():
        return os.environ["RESBENCH_CACHE"]


if __name__ == "__main__":
    raise SystemExit(main())
