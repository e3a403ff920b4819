"""Run one resolved cell and build its record; score any policy under the protocol.

``run_cell`` is a pure function of the cell (plus the machine): it writes no record itself, so
the CLI, the local process pool and Ray executors all write records the same way
(``resbench.results.records.write_json_atomic``). It takes the cell resolved once
(``resbench.cell.resolve_cell``) and builds the task, env and method from that data only.

Order of a run: the method trains for its budget (``Method.train``; nothing for fixed methods),
then **the runner** runs the returned policy on the protocol's whole evaluation set and records
every episode (``score_policy``) — the one scoring path for every method and for ``benchmark
eval``.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Callable

from resbench.baselines.base import (Policy, RunContext, Trained, curve_point, evaluate,
                                     evaluate_batched)
from resbench.baselines.methods import load_method_class
from resbench.cell import Cell, ResolvedCell, resolve_cell
from resbench.datasets import demos_for, teacher_dataset_for
from resbench.provenance import code_identity
from resbench.results.records import SCHEMA, now_utc, validate_record, write_json_atomic
from resbench.core.config import apply_overrides, to_dict
from resbench.tasks.env import EnvSpec, TaskEnv
from resbench.tasks.registry import TaskSpec
from resbench.tasks.sim import engine_version

Progress = Callable[[int, int, str], None]
POLICY_SIDECAR = "policy.json"
"""Beside a learner's saved policy: its policy class, config, seed and files (written by the
method) and the run's provenance — method, task, engine, budget, spec hash, task config (added
by the runner). ``benchmark eval --policy DIR`` and leaderboard artifacts read it."""


def work_dir_for(out_dir: Path | str, rc: ResolvedCell) -> Path:
    """Where a learner of ``rc`` checkpoints under ``out_dir``: ``OUT/.work/<cell key>-<spec
    hash>-<source hash>``, so a checkpoint of another spec or other code is never resumed."""
    from resbench.provenance import source_hash
    return Path(out_dir) / ".work" / f"{rc.cell.key}-{rc.spec_hash}-{source_hash()[:8]}"


def build_task_config(rc: ResolvedCell):
    """The task's config object rebuilt from the resolved data (checked to round-trip)."""
    spec = TaskSpec(**{**rc.task["spec"], "engines": tuple(rc.task["spec"]["engines"])})
    cls = spec.load_class()
    cfg = apply_overrides(cls.config_class(), rc.task["config"], "task")
    if to_dict(cfg) != rc.task["config"]:
        raise ValueError(f"the resolved task config of {rc.cell.key} does not round-trip")
    return spec, cfg


def build_method(rc: ResolvedCell):
    """The method instance with the resolved config (checked to round-trip); a record's entry
    point from before the baselines moved loads through ``MOVED_ENTRY_POINTS``."""
    cls = load_method_class(rc.method["entry_point"])
    cfg = apply_overrides(cls.config_class(), rc.method["config"], "method")
    if to_dict(cfg) != rc.method["config"]:
        raise ValueError(f"the resolved method config of {rc.cell.key} does not round-trip")
    return cls(cfg)


def make_env_factory(rc: ResolvedCell) -> EnvSpec:
    """A factory of fresh envs of the resolved task config on the cell's engine: an
    ``EnvSpec`` (data, so env worker processes receive it as JSON, not pickled code)."""
    spec, cfg = build_task_config(rc)
    return EnvSpec(spec.entry_point, to_dict(cfg), rc.cell.backend)


def make_teacher_dataset(rc: ResolvedCell, spec: TaskSpec, task_cfg,
                         progress: Progress | None = None) -> Callable[..., Path]:
    """``RunContext.teacher_dataset`` of ``rc``: ``(n, noise, root_seed=None)`` → the cached
    HDF5 dataset of ``n`` teacher episodes of the cell's task config on its engine, reset from
    the training seeds of ``root_seed`` (default the cell's root seed;
    ``resbench.datasets.teacher_dataset_for``). For a task without a teacher, a function that
    raises saying so."""
    if not spec.teacher_entry_point:
        from resbench.tasks.demos.collect import no_teacher_error

        def none(n: int, noise: float, root_seed: int | None = None) -> Path:
            raise no_teacher_error(spec)
        return none
    return lambda n, noise, root_seed=None: teacher_dataset_for(
        spec, task_cfg, rc.cell.backend, n, noise,
        rc.cell.seed if root_seed is None else root_seed, progress=progress)


def score_policy(rc: ResolvedCell, policy: Policy, curve: list[dict], extra: dict,
                 make_env: Callable[[], TaskEnv], wall_start: float,
                 progress: Progress | None = None, workers: int = 0) -> dict:
    """Run ``policy`` on the protocol's evaluation set of ``rc`` and return the ok record.

    With ``workers >= 1`` and a stateless policy (``policy.stateless``) the episodes run over
    that many worker processes, one env each (``evaluate_batched``; the same outcomes),
    otherwise one after another in this process; the record's ``extra["eval_workers"]`` says
    which (0: this process)."""
    seeds = rc.protocol_obj.eval_seeds(rc.cell.seed)
    batched = workers >= 1 and getattr(policy, "stateless", False)
    extra = {**extra, "eval_workers": workers if batched else 0}
    if batched:
        from resbench.baselines.envs.batch import WorkerPool
        pool = WorkerPool(make_env, [1] * workers, wrist_of=None)
        try:
            outs = evaluate_batched(pool, policy, seeds, progress)
        finally:
            pool.close()
    else:
        env = make_env()
        try:
            outs = evaluate(env, policy, seeds, progress)
        finally:
            env.close()
    episodes = [o.to_record() for o in outs]
    success = [o.success for o in outs]
    final = curve_point(rc.cell.train_episodes, success,
                        mean_return=sum(o.ret for o in outs) / len(outs))
    record = {
        "schema": SCHEMA, "status": "ok", **rc.to_dict(), "code": code_identity(),
        "engine": {"name": rc.cell.backend, "version": engine_version(rc.cell.backend)},
        "episodes": episodes, "success_rate": final["success_rate"],
        "curve": [*curve, final], "extra": extra,
        "wall_time_s": time.perf_counter() - wall_start, "created": now_utc(), "error": None,
    }
    return validate_record(record)


def run_cell(cell: ResolvedCell | Cell, work_dir: Path | None = None,
             progress: Progress | None = None, keep_policy: bool = False) -> dict:
    """Train ``cell``'s method, score it under the protocol and return the record.

    ``work_dir`` is where a learning method may checkpoint (and resume from). Errors propagate;
    executors turn them into failed records. With ``keep_policy`` the returned dict carries the
    final policy under the non-JSON key ``"_policy"`` (the CLI uses it for ``--video``).
    ``resbench.results.fingerprint.run_sealed`` is this plus the record's fingerprint.
    """
    rc = cell if isinstance(cell, ResolvedCell) else resolve_cell(cell)
    t0 = time.perf_counter()
    spec, task_cfg = build_task_config(rc)
    method = build_method(rc)
    make_env = make_env_factory(rc)
    protocol = rc.protocol_obj
    ctx = RunContext(
        make_env=make_env,
        demos=lambda n, seed: demos_for(spec, task_cfg, n, seed),
        seed=rc.cell.seed, train_episodes=rc.cell.train_episodes,
        train_seeds=protocol.train_seeds(rc.cell.seed, rc.cell.train_episodes),
        curve_budgets=protocol.curve_budgets(rc.cell.train_episodes),
        curve_seeds=protocol.curve_seeds(rc.cell.seed),
        max_episode_steps=task_cfg.episode_steps, work_dir=work_dir,
        progress=progress or (lambda done, total, msg: None),
        teacher_dataset=make_teacher_dataset(rc, spec, task_cfg, progress))
    trained: Trained = method.train(ctx)
    extra = dict(trained.extra)
    if trained.checkpoint is not None and method.policy_class is not None:
        extra["checkpoint"] = str(trained.checkpoint)
        side = Path(trained.checkpoint) / POLICY_SIDECAR
        meta = json.loads(side.read_text())      # the method's: class, config, files, ...
        if meta.get("policy_class") != method.policy_class:
            raise ValueError(f"{side} names policy class {meta.get('policy_class')!r}, not "
                             f"{method.policy_class!r}")
        meta.update({"method": rc.method["name"], "task": rc.task["id"],
                     "trained_on": rc.cell.backend, "train_episodes": rc.cell.train_episodes,
                     "spec_hash": rc.spec_hash, "task_config": rc.task["config"]})
        write_json_atomic(side, meta)
    record = score_policy(rc, trained.policy, trained.curve, extra, make_env, t0, progress,
                          workers=trained.eval_workers)
    if keep_policy:
        record["_policy"] = trained.policy
    return record
