"""The ``benchmark`` command line (also ``python -m resbench``).

Library code raises; only this module turns errors into messages and exit codes: 0 ok; 1 some
cells of a sweep failed (their records say why); 2 bad input — an unknown task, method or
engine, a bad flag, ``--set`` field or sweep key, a value out of range — always one line
``benchmark: error: ...`` naming what was wrong and what is allowed, before any file is
written; 3 an unexpected internal error (one line; ``RESBENCH_DEBUG=1`` shows the traceback);
130 interrupted (finished records are kept; rerun to resume).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import traceback
from pathlib import Path

from resbench.args import (DEFAULT_OUT, EXIT_USAGE, OneLineParser, UsageError, non_negative_int,
                           parse_seeds, parse_set, positive_int, say)

EXIT_OK, EXIT_INTERNAL, EXIT_INTERRUPTED = 0, 3, 130


class _Progress:
    """A tqdm bar on a terminal, plain lines otherwise."""

    def __init__(self, label: str):
        self.label = label
        self.bar = None
        self.tty = sys.stderr.isatty()

    def __call__(self, done: int, total: int, msg: str) -> None:
        if self.tty:
            if self.bar is None or self.bar.total != total:
                from tqdm import tqdm
                if self.bar is not None:
                    self.bar.close()
                self.bar = tqdm(total=total, desc=self.label, unit="ep", leave=False)
            self.bar.n = done
            self.bar.set_postfix_str(msg)
            self.bar.refresh()
        else:
            print(f"{self.label}: {done}/{total} {msg}", file=sys.stderr, flush=True)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


class _Removed(argparse.Action):
    """A flag that is gone: using it is an error naming its replacement."""

    def __init__(self, option_strings, dest, replacement: str = "", **kw):
        self.replacement = replacement
        super().__init__(option_strings, dest, nargs="?", help=argparse.SUPPRESS, **kw)

    def __call__(self, parser, namespace, values, option_string=None):
        parser.error(f"{option_string} is gone: {self.replacement}")


def cmd_list(args) -> int:
    from resbench.baselines.methods import methods
    from resbench.tasks import aliases, registry
    al = {v: k for k, v in aliases().items()}
    print("Tasks:")
    for spec in registry.values():
        alias = f" (alias: {al[spec.id]})" if spec.id in al else ""
        print(f"  {spec.id}{alias}  version {spec.version}  engines: {', '.join(spec.engines)}")
        print(f"      {spec.summary}")
        print(f"      action: {spec.action_summary}")
        print(f"      observation: {spec.observation_summary}")
    print("Methods:")
    for m in methods.values():
        print(f"  {m.name:<26} {'learns' if m.learns else 'fixed '}  {m.summary}")
    return EXIT_OK


def summary_table(records: list[dict]) -> str:
    """Per-seed success and the mean of each task metric (whatever the task defines)."""
    names = sorted(set.intersection(*[set(e["metrics"]) for r in records
                                      for e in r["episodes"]]))
    head = "| seed | budget | episodes | success | " + "".join(f"mean {n} | " for n in names) \
        + "wall (s) |"
    lines = [head, "|" + "---:|" * (5 + len(names))]
    for r in records:
        eps = r["episodes"]
        cols = [str(r["cell"]["seed"]), str(r["cell"]["train_episodes"]), str(len(eps)),
                f"{100 * r['success_rate']:.0f}%"]
        cols += [f"{sum(e['metrics'][n] for e in eps) / len(eps):.2f}" for n in names]
        lines.append("| " + " | ".join(cols + [f"{r['wall_time_s']:.0f}"]) + " |")
    return "\n".join(lines)


def _check_out(out: Path) -> Path:
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out {out}: exists and is not a directory")
    return out


def _check_video(path: str | None) -> None:
    if path is None:
        return
    if not path.endswith(".mp4"):
        raise UsageError(f"--video {path}: the file must end in .mp4")
    parent = Path(path).parent
    if not parent.is_dir():
        raise UsageError(f"--video {path}: directory {parent} does not exist")


def _prepare(out: Path, rc, force: bool, reuse_stale: bool):
    """(skip record or None) for one cell: skip current records, keep stale ones aside."""
    from resbench.results.records import keep_stale, load_record, record_path, record_status
    path = record_path(out, rc.cell)
    status, detail = record_status(out, rc)
    label = f"seed {rc.cell.seed}"
    if status == "done" and not force:
        say(f"{label}: current record exists, skipped ({path}); --force reruns it")
        return load_record(path)
    if status == "stale":
        if reuse_stale and not force:
            say(f"{label}: stale record reused (--reuse-stale): {detail}")
            return load_record(path)
        kept = keep_stale(path)
        say(f"{label}: stale record ({detail}); kept as {kept.name}, rerunning")
    elif status in ("corrupt", "failed"):
        say(f"{label}: {status} record ({detail}); rerunning")
    return None


def cmd_run(args) -> int:
    from resbench.cell import Cell, resolve_cell
    from resbench.results.records import record_path, write_json_atomic
    overrides = parse_set(args.set)
    seeds = parse_seeds(args.seeds)
    out = _check_out(Path(args.out))
    _check_video(args.video)
    cells = [resolve_cell(Cell(task=args.task, method=args.method, backend=args.backend,
                               seed=s, train_episodes=args.train_episodes or 0,
                               overrides=overrides)) for s in seeds]   # all checked first
    from resbench.results.fingerprint import run_sealed
    from resbench.runner import work_dir_for
    records = []
    for rc in cells:
        kept = None if args.video else _prepare(out, rc, args.force, args.reuse_stale)
        if kept is not None:
            records.append(kept)
            continue
        work = work_dir_for(out, rc)
        if args.force and work.exists():
            shutil.rmtree(work)
        progress = _Progress(f"{rc.cell.method} {rc.cell.backend} seed {rc.cell.seed}")
        try:
            rec = run_sealed(rc, work_dir=work, progress=progress, keep_policy=bool(args.video))
        finally:
            progress.close()
        policy = rec.pop("_policy", None)
        path = write_json_atomic(record_path(out, rc.cell), rec)
        say(f"seed {rc.cell.seed}: success {100 * rec['success_rate']:.0f}% on "
            f"{len(rec['episodes'])} held-out episodes -> {path}")
        if "checkpoint" in rec["extra"]:
            say(f"  policy checkpoint: {rec['extra']['checkpoint']} (benchmark eval --policy)")
        records.append(rec)
        if args.video and policy is not None and rc is cells[0]:
            _write_video(args.video, rc, policy)
    _print_summary(records)
    return EXIT_OK


def _print_summary(records: list[dict]) -> None:
    c = records[0]["cell"]
    print(f"\n{c['task']} / {c['method']} / {c['backend']}  "
          f"(protocol {records[0]['spec']['protocol']['name']})")
    print(summary_table(records))
    if len(records) > 1:
        rates = [r["success_rate"] for r in records]
        print(f"\nsuccess rate over {len(rates)} seeds: mean {100 * sum(rates) / len(rates):.1f}%")


def _write_video(path: str, rc, policy) -> None:
    from resbench.runner import build_task_config
    from resbench.tasks.env import TaskEnv
    from resbench.tasks.sim import RenderUnavailable
    from resbench.video import record_episode
    spec, cfg = build_task_config(rc)
    env = TaskEnv(spec.load_class()(cfg), rc.cell.backend, render_mode="rgb_array")
    try:
        seed = rc.protocol_obj.eval_seeds(rc.cell.seed)[0]
        record_episode(env, policy, seed=seed, path=Path(path))
        say(f"video of evaluation episode 0 -> {path}")
    except RenderUnavailable as e:
        say(f"no video: {e}")
    finally:
        env.close()


def cmd_eval(args) -> int:
    from resbench.evaluate import locate_policy, resolve_eval_cell, run_eval
    from resbench.results.records import record_path, write_json_atomic
    overrides = parse_set(args.set)
    seeds = parse_seeds(args.seeds)
    out = _check_out(Path(args.out))
    ref = locate_policy(args.policy)
    cells = [resolve_eval_cell(args.task, args.backend, s, ref, args.name, overrides)
             for s in seeds]
    records = []
    for rc in cells:
        kept = _prepare(out, rc, args.force, args.reuse_stale)
        if kept is not None:
            records.append(kept)
            continue
        progress = _Progress(f"eval {rc.cell.method} {rc.cell.backend} seed {rc.cell.seed}")
        try:
            rec = run_eval(rc, ref, progress, workers=args.workers)
        finally:
            progress.close()
        path = write_json_atomic(record_path(out, rc.cell), rec)
        if args.workers and not rec["extra"].get("eval_workers"):
            say(f"--workers {args.workers}: the policy is not stateless (its action may depend "
                f"on the episode so far), so its episodes ran one after another in this "
                f"process")
        say(f"seed {rc.cell.seed}: success {100 * rec['success_rate']:.0f}% -> {path}")
        records.append(rec)
    _print_summary(records)
    return EXIT_OK


def _noise(text: str) -> float:
    """argparse type of ``--noise``: a finite number >= 0."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not 0 <= v < float("inf"):
        raise argparse.ArgumentTypeError(f"{text} must be a finite number >= 0 (the std of "
                                         f"the teacher's action noise)")
    return v


def noise_label(noise: float) -> str:
    """``noise`` as written in a dataset's file name: the shortest text that reads back as it
    (``0``, ``0.05``, ``1e-05``)."""
    short = f"{noise:g}"
    return short if float(short) == noise else repr(float(noise))


def teacher_demos_path(out: Path, task_id: str, backend: str, n: int, noise: float,
                       seed: int) -> Path:
    """``<out>/<task id>-<backend>-n<N>-noise<S>-seed<ROOT>.h5`` (``benchmark demos``)."""
    return Path(out) / f"{task_id}-{backend}-n{n}-noise{noise_label(noise)}-seed{seed}.h5"


def _teacher_demos(args, spec, task_overrides: dict | None) -> int:
    """``benchmark demos`` for a task with a scripted teacher: an HDF5 dataset, resumable."""
    import time

    from resbench.cell import check_placement
    from resbench.datasets import teacher_seeds
    from resbench.tasks.demos.collect import CollectionError, collect_dataset
    from resbench.tasks.demos.dataset import DatasetError, load_dataset, sidecar_path
    if args.backend is None:
        raise UsageError(f"--backend is required for {spec.id}: its teacher's demonstrations are "
                         f"simulated on an engine ({', '.join(spec.engines)})")
    check_placement(spec, args.backend, args.seed)
    out = _check_out(Path(args.out))
    noise = 0.0 if args.noise is None else args.noise
    path = teacher_demos_path(out, spec.id, args.backend, args.n, noise, args.seed)
    seeds, source = teacher_seeds(args.seed, args.n)
    progress = _Progress(f"demos {spec.id} {args.backend}")
    first: list[int] = []

    def report(done: int, total: int, msg: str) -> None:
        if not first:
            first.append(done)
        progress(done, total, msg)

    t0 = time.perf_counter()
    try:
        collect_dataset(spec.id, args.backend, path, args.n, noise, seeds, task_overrides,
                        strategy=args.strategy, progress=report, seed_source=source)
    except CollectionError as e:   # e.g. no teacher strategy of that name
        raise UsageError(str(e)) from None
    except DatasetError as e:      # another collection at this path; nothing was changed
        raise UsageError(f"{e} (the file name holds no --set overrides: give another --out "
                         f"for another task config)") from None
    finally:
        progress.close()
    wall = time.perf_counter() - t0
    eps = load_dataset(path).episodes
    ok = sum(e["success"] for e in eps)
    resumed = "" if not first or not first[0] else \
        "; already complete, nothing collected" if first[0] == len(eps) else \
        f"; resumed after {first[0]} episodes already collected"
    print(f"{len(eps)} teacher episodes of {spec.id} on {args.backend} (noise {noise_label(noise)}"
          f", strategy {args.strategy or 'sampled per episode'}) -> {path} (+ "
          f"{sidecar_path(path).name}); teacher success {ok}/{len(eps)} "
          f"({100 * ok / len(eps):.0f}%); wall time {wall:.1f} s{resumed}")
    return EXIT_OK


def cmd_demos(args) -> int:
    from resbench.datasets import demo_metadata, save_demos
    from resbench.tasks.env import make_task
    from resbench.core.entry_points import load_entry_point
    from resbench.tasks.registry import resolve
    from resbench.tasks.sim import check_engine_name
    overrides = parse_set(args.set)
    if set(overrides) - {"task"}:
        raise UsageError("demos takes task overrides only (--set task.FIELD=VALUE)")
    spec = resolve(args.task)
    if args.backend is not None:
        check_engine_name(args.backend)
    if spec.teacher_entry_point:
        return _teacher_demos(args, spec, overrides.get("task"))
    teacher_flags = [flag for flag, value in (("--noise", args.noise), ("--strategy",
                     args.strategy), ("--backend", args.backend)) if value is not None]
    if teacher_flags:
        raise UsageError(f"{', '.join(teacher_flags)}: task {spec.id} has no scripted teacher; "
                         f"its demonstrations are computed without an engine "
                         f"({spec.demos_entry_point or 'none'}): use --n, --seed, --out, --set")
    if not spec.demos_entry_point:
        raise UsageError(f"task {spec.id} has no demonstration source (neither a scripted "
                         f"teacher nor a demos entry point)")
    spec, task = make_task(args.task, overrides.get("task"))
    demos = load_entry_point(spec.demos_entry_point)(task.config, args.n, args.seed)
    stem = Path(args.out) / f"{spec.id}-n{args.n}-seed{args.seed}"
    npz, meta = save_demos(stem, demos, demo_metadata(spec, task.config, args.n, args.seed))
    print(f"{args.n} demonstrations of {spec.id}, shape {demos.shape} -> {npz}, {meta}")
    return EXIT_OK


def _records(root: str) -> list[dict]:
    from resbench.results.tables import load_cells
    if not Path(root).is_dir():
        raise UsageError(f"no results directory {root}: pass the --out directory of a run or "
                         f"sweep")
    records, skipped = load_cells(root)
    for path, reason in skipped:
        say(f"skipped {path}: {reason}")
    if not records:
        raise UsageError(f"no valid result records under {root}; run `benchmark run` first")
    return records


def cmd_table(args) -> int:
    from resbench.results.tables import score_table, to_markdown, write_csv, write_json
    rows = score_table(_records(args.root), baseline=args.baseline, rng_seed=args.seed)
    print(to_markdown(rows))
    if args.csv:
        say(f"csv -> {write_csv(rows, args.csv)}")
    if args.json:
        say(f"json -> {write_json(rows, args.json)}")
    return EXIT_OK


def cmd_plot(args) -> int:
    from resbench.results.plots import plot_curves
    if not args.out.endswith(".png"):
        raise UsageError(f"--out {args.out}: the plot is a PNG; give a path ending in .png")
    print(f"plot -> {plot_curves(_records(args.root), args.out)}")
    return EXIT_OK


def cmd_study(args) -> int:
    from resbench import studies
    from resbench.studies import steps
    if args.name == "list":
        for st in studies.listed():
            budget = f"{st.train_episodes} training episodes" if st.train_episodes is not None \
                else f"{st.budget_steps} env steps"
            print(f"{st.name}: {st.title}; {len(st.arms)} arms x {len(st.seeds)} seeds, "
                  f"{budget} a run")
            for a in st.arms:
                print(f"    {a.label}: {a.method} on {a.task} {json.dumps(a.method_overrides)}")
        return EXIT_OK
    if args.name == "all":
        return _study_all(args)
    try:
        study = studies.get_study(args.name)
    except ValueError as e:
        raise UsageError(str(e)) from None
    return _one_study(study, args)


def _one_study(study, args) -> int:
    """``benchmark study NAME``: run ``study`` (its hooks, or the common steps), then its
    table."""
    from resbench import studies
    from resbench.studies import steps
    if study.per_engine:
        if args.backend is None:
            raise UsageError("give --backend pybullet or --backend sapien (a study runs on one "
                             "engine at a time)")
        from resbench.tasks.sim import check_engine_name
        check_engine_name(args.backend)
    if args.arms:
        unknown = [a for a in args.arms if a not in {arm.label for arm in study.arms}]
        if unknown:
            raise UsageError(f"--arms {' '.join(unknown)}: not an arm of {study.name}; its arms: "
                             f"{', '.join(a.label for a in study.arms)}")
        import dataclasses
        study = dataclasses.replace(study, arms=tuple(a for a in study.arms
                                                      if a.label in args.arms))
    if args.eval_episodes is not None and not study.hooks.eval_episodes:
        takes = ", ".join(s.name for s in studies.STUDIES.values() if s.hooks.eval_episodes)
        raise UsageError(f"--eval-episodes is for {takes}; {study.name} scores on the "
                         f"protocol's whole evaluation set")
    if args.analysis_only and study.hooks.analysis is None:
        owners = ", ".join(f"the {s.name} study ({s.hooks.analysis_about})"
                           for s in studies.STUDIES.values() if s.hooks.analysis is not None)
        raise UsageError(f"--analysis-only is for {owners}; {study.name} has no analysis step")
    from resbench.sweeps.progress import Progress
    request = studies.StudyRequest(
        backend=args.backend, out=args.out,
        seeds=None if args.seeds is None or args.table_only else tuple(parse_seeds(args.seeds)),
        budget_steps=args.budget_steps, workers=args.workers, reuse_stale=args.reuse_stale,
        score_only=args.score_checkpoints, eval_episodes=args.eval_episodes,
        executor=lambda: _study_executor(args),
        progress=Progress, say=say)
    if not args.table_only:
        md = steps.analyse(study, request)
        if md is not None:
            print(md)
            if args.analysis_only:
                say(f"analysis in {Path(args.out) / study.name}")
                return EXIT_OK
        steps.run(study, request)
    try:
        md, closing = steps.report(study, request)
    except studies.MissingRecords as e:
        raise UsageError(str(e)) from None
    print(md)
    if closing is not None:
        say(closing)
    return EXIT_OK


def _study_all(args) -> int:
    """``benchmark study all --backend B``: every study of ``studies.ALL`` on ``B`` in turn,
    each resumable as on its own; per study its wall time, written with the machine's load and
    speed (a write-on-paper teacher's env and raw steps/s on ``B``, measured first) to
    ``OUT/all-B.json`` after each study, so the total of an interrupted run adds up on
    resume."""
    import os
    import time

    from resbench import studies
    from resbench.results.records import write_json_atomic
    if args.backend is None:
        raise UsageError("give --backend pybullet or --backend sapien (`study all` runs every "
                         "hand study on one engine)")
    if args.arms or args.eval_episodes is not None or args.analysis_only:
        raise UsageError("--arms, --eval-episodes and --analysis-only are for one study; "
                         "`study all` runs every arm of each")
    from resbench.tasks.sim import check_engine_name
    check_engine_name(args.backend)
    path = Path(args.out) / f"all-{args.backend}.json"
    try:
        log = json.loads(path.read_text())
    except (OSError, ValueError):
        log = {"backend": args.backend, "studies": {}}
    if not args.table_only:
        log.setdefault("machine", []).append({"at": time.strftime("%Y-%m-%dT%H:%M:%SZ",
                                                                  time.gmtime()),
                                              "cpus": os.cpu_count(),
                                              **_machine_speed(args.backend)})
    for name in studies.ALL:
        study = studies.get_study(name)
        if args.backend not in study.backends:
            say(f"{name}: not run on {args.backend}")
            continue
        say(f"== study {name} ({len(study.arms)} arms x "
            f"{len(study.seeds) if args.seeds is None else len(parse_seeds(args.seeds))} seeds)")
        t0, load0 = time.perf_counter(), os.getloadavg()[0]
        rc = _one_study(study, args)
        entry = log["studies"].setdefault(name, {"runs": []})
        entry["runs"].append({"wall_s": time.perf_counter() - t0, "exit": rc,
                              "load_average_1min_start": load0,
                              "load_average_1min_end": os.getloadavg()[0],
                              "table_only": bool(args.table_only)})
        entry["wall_s_total"] = sum(r["wall_s"] for r in entry["runs"] if not r["table_only"])
        log["wall_s_total"] = sum(e["wall_s_total"] for e in log["studies"].values())
        path.parent.mkdir(parents=True, exist_ok=True)
        write_json_atomic(path, log)
        if rc != EXIT_OK:
            return rc
    say(f"all studies on {args.backend}: {log.get('wall_s_total', 0) / 3600:.1f} h of wall time "
        f"over this and earlier runs (-> {path})")
    return EXIT_OK


def _machine_speed(backend: str) -> dict:
    """The machine's speed as the suite sees it: one write-on-paper teacher episode's env and
    raw engine steps/s on ``backend`` (``benchmark bench hand-task``'s measure)."""
    from resbench.bench.hand_task import step_rates
    from resbench.bench.solver_iterations import build
    env, teacher = build("write-on-paper", backend, 0)
    try:
        r = step_rates(env, teacher, 1)
    finally:
        env.close()
    return {"reference": "write-on-paper teacher, 1 episode", "backend": backend,
            "env_steps_per_s": r["env_steps_per_s"], "raw_steps_per_s": r["raw_steps_per_s"]}


def _study_executor(args):
    """The executor of a study's cells (``--executor``, ``--workers``, ``--address``)."""
    from resbench.sweeps.executors import ExecutorError, LocalExecutor
    try:
        if args.executor == "ray":
            from resbench.sweeps.executors import RayExecutor
            return RayExecutor(address=args.address, num_cpus=args.workers)
        return LocalExecutor(args.workers)
    except ExecutorError as e:
        raise UsageError(str(e)) from None


def _add_cell_args(s: argparse.ArgumentParser) -> None:
    s.add_argument("--backend", default="pybullet", help="physics engine: pybullet or sapien")
    s.add_argument("--seeds", nargs="+", default=["0"], metavar="SEED",
                   help="root seeds: 0 1 2, or an inclusive range 0-4 (default 0)")
    s.add_argument("--out", default=DEFAULT_OUT,
                   help=f"directory of result records (default {DEFAULT_OUT})")
    s.add_argument("--set", action="append", metavar="SECTION.FIELD=VALUE",
                   help="override, e.g. task.clearance=0.003 or protocol.eval_episodes=20 "
                        "(repeatable; SECTION is task, method or protocol)")
    s.add_argument("--force", action="store_true", help="rerun seeds that have a current record")
    s.add_argument("--reuse-stale", action="store_true",
                   help="keep a record made from another resolved spec or other code instead "
                        "of rerunning it")
    s.add_argument("--episodes", action=_Removed,
                   replacement="use --train-episodes N for a learner's training budget; "
                               "evaluation episodes are the protocol's (default 50, "
                               "--set protocol.eval_episodes=N)")


def build_parser() -> argparse.ArgumentParser:
    p = OneLineParser(prog="benchmark", description="ResBench: residual-RL benchmark")
    sub = p.add_subparsers(dest="command", required=True, parser_class=OneLineParser)

    s = sub.add_parser("list", help="tasks and methods (imports no physics engine)")
    s.set_defaults(func=cmd_list)

    from resbench.info import add_info_parser
    add_info_parser(sub)

    s = sub.add_parser("run", help="train (learners) and score a method under the protocol, "
                                   "one record per seed")
    s.add_argument("task", help="task id or alias, e.g. block-insertion")
    s.add_argument("method", help="method name, e.g. promp (see benchmark list)")
    _add_cell_args(s)
    s.add_argument("--train-episodes", type=positive_int, metavar="N",
                   help="training budget of a learner (required for learners; fixed methods "
                        "have none)")
    s.add_argument("--video", metavar="PATH.mp4",
                   help="also record evaluation episode 0 of the first seed as MP4")
    s.set_defaults(func=cmd_run)

    s = sub.add_parser("eval", help="score a saved policy or module:factory under the protocol")
    s.add_argument("task", help="task id or alias")
    s.add_argument("--policy", required=True,
                   help="checkpoint directory (printed by a learner's run), its record, or "
                        "module:factory with factory(env) -> policy(obs, step)")
    s.add_argument("--name", help="method name of the records (default: <method>@<engine "
                                  "trained on>, or policy-<module>.<factory>)")
    s.add_argument("--workers", type=non_negative_int, default=0, metavar="N",
                   help="run the episodes over N worker processes, one env each, where the "
                        "policy is stateless (a residual-PPO checkpoint; the same outcomes); "
                        "default 0: one env in this process")
    _add_cell_args(s)
    s.set_defaults(func=cmd_eval)

    s = sub.add_parser("demos", help="write a task's scripted demonstrations: a teacher's "
                                     "HDF5 dataset (resumable), or block insertion's npz + json")
    s.add_argument("task")
    s.add_argument("--n", type=positive_int, default=20, help="demonstrations (default 20)")
    s.add_argument("--seed", type=non_negative_int, default=0,
                   help="root seed; a teacher's episodes reset from its training seed stream")
    s.add_argument("--out", default=f"{DEFAULT_OUT}/demos")
    s.add_argument("--set", action="append", metavar="task.FIELD=VALUE")
    s.add_argument("--backend", help="engine the teacher runs on (required for tasks with a "
                                     "teacher): pybullet or sapien")
    s.add_argument("--noise", type=_noise, metavar="STD",
                   help="std of the teacher's Gaussian action noise, action units (default 0)")
    s.add_argument("--strategy", metavar="NAME",
                   help="one teacher strategy for every episode (default: sampled uniformly)")
    s.set_defaults(func=cmd_demos)

    s = sub.add_parser("table", help="scored table (IQM, 95%% CI, PoI) from result records")
    s.add_argument("root", nargs="?", default=DEFAULT_OUT, help="directory of result records")
    s.add_argument("--baseline", default="promp", help="method the PoI compares against")
    s.add_argument("--csv", metavar="PATH", help="also write the table as CSV")
    s.add_argument("--json", metavar="PATH", help="also write the table as JSON")
    s.add_argument("--seed", type=non_negative_int, default=0,
                   help="root seed of the bootstrap")
    s.add_argument("--budgets", action=_Removed,
                   replacement="a row's budget is its records' --train-episodes; learning "
                               "curves are in `benchmark plot`")
    s.set_defaults(func=cmd_table)

    s = sub.add_parser("plot", help="learning curves (PNG) from result records")
    s.add_argument("root", nargs="?", default=DEFAULT_OUT)
    s.add_argument("--out", default=f"{DEFAULT_OUT}/curves.png")
    s.set_defaults(func=cmd_plot)

    from resbench.sweeps.cli import add_sweep_parser
    from resbench.tasks.registry import resolve
    add_sweep_parser(sub, resolve_task=lambda t: resolve(t).id)

    s = sub.add_parser("study", help="run a study (its sweeps), then its scored table and figure",
                       description="Run every arm of a study on one engine (resumable sweeps), "
                                   "then write its scored table (with the published numbers) "
                                   "and figure under OUT/NAME. `benchmark study list` lists "
                                   "the studies with their arms and budgets.")
    s.add_argument("name", help="study name, `transfer` (block insertion across engines: "
                                "trained on both, or on --backend only, scored on the other), "
                                "`robustness` (trained policies under perturbations), "
                                "`all` (the six hand studies and study 6 from the stronger "
                                "prior, in turn, timed), or `list`")
    s.add_argument("--backend", default=None, help="physics engine: pybullet or sapien")
    s.add_argument("--out", default="runs/studies", help="root of the studies' records "
                                                         "(default runs/studies)")
    s.add_argument("--seeds", nargs="+", metavar="SEED", default=None,
                   help="root seeds (default: the study's), e.g. 0 1 2 or 0-4")
    s.add_argument("--budget-steps", type=positive_int, default=None,
                   help="env steps per run (default: the study's budget)")
    s.add_argument("--workers", type=positive_int, default=1,
                   help="cells at once (default 1: a residual-PPO cell already runs 2 env "
                        "worker processes)")
    s.add_argument("--executor", choices=("local", "ray"), default="local")
    s.add_argument("--address", default=None, help="Ray cluster address")
    s.add_argument("--reuse-stale", action="store_true")
    s.add_argument("--arms", nargs="+", metavar="LABEL", default=None,
                   help="run and table only these arms of the study (labels as `benchmark "
                        "study list` prints them), e.g. block-insertion/promp")
    s.add_argument("--eval-episodes", type=positive_int, default=None, metavar="N",
                   help="robustness: score on the first N of the protocol's held-out "
                        "episodes (a quick check; default the protocol's 50)")
    s.add_argument("--table-only", action="store_true",
                   help="write the table and figure from the records there, run nothing")
    s.add_argument("--analysis-only", action="store_true",
                   help="consistency study: write the t-SNE figure and the subsets' returns "
                        "and similarities, train nothing")
    s.add_argument("--score-checkpoints", action="store_true",
                   help="train nothing: score the saved checkpoints of the records there on "
                        "the whole evaluation set (the study's score), then write the table "
                        "(a full study run does this after its sweeps)")
    s.set_defaults(func=cmd_study)

    from resbench.records_cli import add_records_parser
    add_records_parser(sub)

    from resbench.leaderboard.cli import add_leaderboard_parsers
    from resbench.leaderboard.verify import add_verify_args
    add_leaderboard_parsers(sub, verify_cmd=add_verify_args)

    from resbench.bench.cli import add_parser as add_bench_parser
    add_bench_parser(sub)
    return p


def _one_line(e: BaseException) -> str:
    return " ".join(str(e).split()) or type(e).__name__


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    from resbench.baselines.methods import UnknownMethodError
    from resbench.cell import CellError
    from resbench.evaluate import PolicyError
    from resbench.protocol import ProtocolError
    from resbench.results.records import RecordError
    from resbench.results.tables import TableError
    from resbench.core.config import ConfigError
    from resbench.tasks.registry import UnknownTaskError
    from resbench.tasks.sim import UnknownEngineError
    usage = (UnknownTaskError, UnknownMethodError, UnknownEngineError, ConfigError, UsageError,
             RecordError, CellError, ProtocolError, TableError, PolicyError)
    try:
        return args.func(args)
    except usage as e:
        print(f"benchmark: error: {_one_line(e)}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("benchmark: interrupted; finished records are kept, rerun to resume",
              file=sys.stderr)
        return EXIT_INTERRUPTED
    except Exception as e:  # noqa: BLE001  (the CLI never answers with a bare traceback)
        if os.environ.get("RESBENCH_DEBUG"):
            traceback.print_exc()
        print(f"benchmark: internal error: {type(e).__name__}: {_one_line(e)} (rerun with "
              f"RESBENCH_DEBUG=1 for the traceback, and please report it)", file=sys.stderr)
        return EXIT_INTERNAL


if __name__ == "__main__":
    raise SystemExit(main())
