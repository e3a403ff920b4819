"""The arguments and handlers of ``benchmark bench …`` (``add_parser``). The measurements are in
this package's modules, imported when their command runs (only ``ppo_cost``'s default task list is
read while the parser is built); none imports torch or an engine before it measures."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from resbench.args import UsageError, non_negative_int, positive_float, positive_int
from resbench.bench.ppo_cost import HAND_TASKS
from resbench.tasks.sim import ENGINES


def _resolve_tasks(names: list[str]) -> None:
    """Fail before any measurement when a task name is unknown (``UnknownTaskError``)."""
    from resbench.tasks.registry import resolve
    for name in names:
        resolve(name)


def cmd_env_speed(args: argparse.Namespace) -> int:
    from resbench.bench import env_speed as m
    rows = [m.bench_env(e, args.seconds, args.repeats, args.motion) for e in args.engines]
    if not args.no_maniskill:
        try:
            rows.append(m.bench_maniskill(max(args.seconds, 6.0)))
        except Exception as e:  # reported, not hidden: ManiSkill may need a render device
            rows.append({"engine": "maniskill3 PegInsertionSide-v1", "error": repr(e)})
    print("\n".join(m.table(rows, args.motion, args.seconds, args.repeats)))
    if args.breakdown:
        for e in args.engines:
            b = m.breakdown(e)
            rows.append(b)
            print(m.breakdown_line(b))
    if args.json:
        from resbench.results.records import write_json_atomic
        write_json_atomic(args.json, rows)
    return 0


def cmd_eval_speed(args: argparse.Namespace) -> int:
    _resolve_tasks(args.tasks)
    if args.policy is None:
        from resbench.tasks.env import make_task
        for task in args.tasks:
            if make_task(task)[1].hold_obs_indices is None:
                raise UsageError(f"--tasks {task}: the default wobble policy holds the pose the "
                                 f"observation starts with, and this task names none "
                                 f"(hold_obs_indices); give a saved policy with --policy DIR")
    from resbench.bench import eval_speed as m
    rows = []
    for task in args.tasks:
        for backend in args.engines:
            for epw in args.envs_per_worker:
                row = m.bench(task, backend, args.episodes, args.workers, args.repeats,
                              not args.no_startup, epw, args.policy)
                rows.append(row)
                print(m.line(row), flush=True)
    if args.json:
        from resbench.results.records import write_json_atomic
        write_json_atomic(args.json, rows)
    return 0


def cmd_hand_task(args: argparse.Namespace) -> int:
    from resbench.tasks.registry import resolve
    spec = resolve(args.task)
    from resbench.bench import hand_task as m
    previous = m.result_path(args.out, spec.id, args.backend)
    if (args.skip_teacher or args.skip_speed) and not previous.is_file():
        flag = "--skip-teacher" if args.skip_teacher else "--skip-speed"
        raise UsageError(f"{flag} keeps rows of an existing result file, and there is no "
                         f"{previous}; run once without it")
    m.measure(args.task, args.backend, args.episodes, args.out, args.skip_teacher,
              args.skip_speed)
    return 0


def cmd_solver_iterations(args: argparse.Namespace) -> int:
    from resbench.tasks.registry import resolve
    spec = resolve(args.task)
    from resbench.bench.solver_iterations import REFERENCE_TEACHERS
    if not spec.teacher_entry_point and spec.id not in REFERENCE_TEACHERS:
        raise UsageError(f"task {spec.id} has no scripted teacher or reference controller; "
                         f"solver-iterations measures a teacher's outcomes (the hand tasks have "
                         f"one, block insertion its ProMP with an integral residual)")
    if args.iterations and len(set(args.iterations)) != len(args.iterations):
        raise UsageError(f"--iterations {args.iterations}: each count once, the reference first")
    if args.learner:
        return _solver_learner(args, spec.id)
    from resbench.bench import solver_iterations as m
    counts = list(args.iterations or m.DEFAULT_COUNTS[args.backend])
    out = args.json or Path(args.out) / f"solver_iterations_{spec.id}_{args.backend}.json"
    result = m.measure(spec.id, args.backend, counts, args.episodes, args.rounds,
                       args.speed_episodes, out)
    print("\n".join(m.table(result)))
    print(f"fewest iterations passing the teacher rule: {result['fewest_passing_teacher_rule']} "
          f"(results in {out})")
    return 0


def _solver_learner(args: argparse.Namespace, task: str) -> int:
    """``solver-iterations --learner``: the rule's second half (``solver_learner``)."""
    import json
    from resbench.args import parse_seeds
    from resbench.bench import solver_learner as m
    candidates = args.iterations
    if not candidates:
        teacher = Path(args.out) / f"solver_iterations_{task}_{args.backend}.json"
        try:
            fewest = json.loads(teacher.read_text()).get("fewest_passing_teacher_rule")
        except (OSError, ValueError):
            raise UsageError(f"--learner without --iterations takes the fewest count passing "
                             f"the teacher half from {teacher}, which cannot be read; run "
                             f"`benchmark bench solver-iterations {task} --backend "
                             f"{args.backend}` first, or name the counts") from None
        if fewest is None:
            raise UsageError(f"{teacher}: no count below today's passes the teacher half, so "
                             f"today's count stays and there is nothing for --learner to try")
        candidates = [fewest]
    seeds = parse_seeds(args.seeds)
    if len(seeds) < 3:
        raise UsageError(f"--seeds {args.seeds}: the rule pairs at least 3 seeds")
    out = args.json or Path(args.out) / f"solver_learner_{task}_{args.backend}.json"
    result = m.measure(task, args.backend, candidates, Path(args.out) / "learner", out,
                       seeds=seeds, episodes=args.train_episodes, run_missing=not args.no_run)
    print("\n".join(m.table(result)))
    print(f"fewest iterations passing the learner rule: "
          f"{result['fewest_passing_learner_rule']} (results in {out})")
    return 0


def cmd_ppo_cost(args: argparse.Namespace) -> int:
    _resolve_tasks(args.tasks)
    from resbench.bench import ppo_cost as m
    out = Path(args.out)
    if args.split:
        from resbench.bench import ppo_split
        from resbench.args import parse_set
        over = parse_set(args.set or [])
        for task in args.tasks:
            for engine in args.engines:
                r = ppo_split.measure(task, engine, args.steps, args.seed, out, over)
                if args.json:
                    m.append_json_line(args.json, r)
                print("\n".join(ppo_split.lines(r)), flush=True)
        return 0
    if args.set:
        raise UsageError("--set is for --split runs")
    print("\n".join(m.header(args.steps, args.budget)))
    for task in args.tasks:
        for engine in args.engines:
            for w in args.workers:
                r = m.measure(task, engine, args.steps, w, args.seed, out)
                r["projection"] = m.project(r, args.budget)
                r["budget"] = args.budget
                if args.json:
                    m.append_json_line(args.json, r)
                print(m.line(r), flush=True)
    return 0


def add_parser(subparsers: Any) -> None:
    """Add ``bench`` and its subcommands to ``subparsers`` (from ``add_subparsers``)."""
    b = subparsers.add_parser("bench", help="speed and cost measurements (env, evaluation, hand "
                                            "task, residual-PPO run)",
                              description="The suite's speed and cost measurements.")
    sub = b.add_subparsers(dest="bench_command", required=True, parser_class=type(b))

    s = sub.add_parser(
        "env-speed", help="env vs raw engine stepping of its own trajectory, per engine",
        description="Simulated seconds per wall-clock second: the block-insertion env against "
                    "a replay of its own torques by the engine's own calls, the same with the "
                    "joint state read each step, and the held first torque, in paired rounds "
                    "from the reset of seed 0; and ManiSkill3's CPU PegInsertionSide-v1.")
    s.add_argument("--motion", choices=("demo", "hold"), default="demo",
                   help="set-points: the scripted demonstration (default) or the start pose")
    s.add_argument("--seconds", type=positive_float, default=12.0,
                   help="simulated seconds per timed block (default 12, one episode)")
    s.add_argument("--repeats", type=positive_int, default=5,
                   help="rounds of one env, one raw and one replay block each (default 5)")
    s.add_argument("--engines", nargs="+", choices=ENGINES, default=["pybullet", "sapien"])
    s.add_argument("--no-maniskill", action="store_true",
                   help="leave out ManiSkill3's reference row")
    s.add_argument("--breakdown", action="store_true",
                   help="also time each call of the 1 kHz loop and the 10 Hz work (µs)")
    s.add_argument("--json", metavar="FILE", help="also write the results here (atomically)")
    s.set_defaults(func=cmd_env_speed)

    s = sub.add_parser(
        "eval-speed", help="evaluation episodes/s: one env in turn vs over worker processes",
        description="Evaluation episodes per second: one env running the seeds in turn against "
                    "the batched evaluation over worker processes, best of --repeats, and "
                    "whether their outcomes are identical.")
    s.add_argument("--tasks", nargs="+", default=["write-on-paper-v1"])
    s.add_argument("--engines", nargs="+", choices=ENGINES, default=["sapien", "pybullet"])
    s.add_argument("--episodes", type=positive_int, default=20)
    s.add_argument("--workers", type=positive_int, default=2)
    s.add_argument("--repeats", type=positive_int, default=2)
    s.add_argument("--envs-per-worker", type=positive_int, nargs="+", default=[1],
                   help="envs each worker steps per message (one row per value)")
    s.add_argument("--no-startup", action="store_true",
                   help="time the batched evaluation without its workers' start-up")
    s.add_argument("--policy", metavar="DIR",
                   help="a saved stateless policy (default: the wobble policy)")
    s.add_argument("--json", metavar="FILE", help="also write the rows here (atomically)")
    s.set_defaults(func=cmd_eval_speed)

    s = sub.add_parser(
        "hand-task", help="a hand task's teacher success per noise, env vs raw speed, a frame",
        description="Measure a hand task on one engine: the scripted teacher's success at each "
                    "noise level, env steps per second next to raw engine stepping of the same "
                    "scene, and a still frame; writes OUT/<task>-<backend>.json (and .png).")
    s.add_argument("task", help="hand task id or alias, e.g. trigger-lever")
    s.add_argument("--backend", required=True, choices=ENGINES)
    s.add_argument("--episodes", type=positive_int, default=100,
                   help="teacher episodes per noise level (default 100)")
    s.add_argument("--out", default="results/hand_tasks")
    s.add_argument("--skip-teacher", action="store_true",
                   help="measure speed and the frame only, keeping the teacher rows of an "
                        "existing result file")
    s.add_argument("--skip-speed", action="store_true",
                   help="measure the teacher and the frame only, keeping the speed row of an "
                        "existing result file (e.g. while other jobs load the machine)")
    s.set_defaults(func=cmd_hand_task)

    s = sub.add_parser(
        "solver-iterations", help="a task's teacher outcomes and speed at fewer solver "
                                  "iterations (the rule's first half)",
        description="Run the task's noise-free teacher on the same training-seed episodes at "
                    "each solver-iteration count (task.<engine>_solver_iterations, the first "
                    "the reference), count the episodes that end as the reference's, and time "
                    "env and raw stepping side by side; resumable.")
    s.add_argument("task", help="a task with a scripted teacher, e.g. write-on-paper")
    s.add_argument("--backend", required=True, choices=ENGINES)
    s.add_argument("--iterations", type=positive_int, nargs="+", default=None,
                   help="counts, the reference first (default: SAPIEN 20 10 8 6 4, PyBullet "
                        "50 20 10 5)")
    s.add_argument("--episodes", type=positive_int, default=100,
                   help="teacher episodes per count (default 100, what the rule asks)")
    s.add_argument("--rounds", type=non_negative_int, default=3,
                   help="timing rounds over all counts (default 3)")
    s.add_argument("--speed-episodes", type=positive_int, default=4,
                   help="teacher episodes per timing (default 4)")
    s.add_argument("--out", default="results/solver_iterations",
                   help="folder of the result file (default results/solver_iterations)")
    s.add_argument("--json", metavar="FILE", help="the result file (default OUT/"
                   "solver_iterations_<task>_<engine>.json; with --learner "
                   "OUT/solver_learner_<task>_<engine>.json)")
    s.add_argument("--learner", action="store_true",
                   help="the rule's second half instead: residual-PPO runs at today's count and "
                        "at each of --iterations (default: the fewest passing the teacher half, "
                        "from OUT), paired on --seeds, records under OUT/learner; resumable")
    s.add_argument("--seeds", nargs="+", default=["100-102"],
                   help="with --learner: root seeds no study uses (default 100-102)")
    s.add_argument("--train-episodes", type=positive_int, default=None,
                   help="with --learner: training episodes per run (default: 200k env steps)")
    s.add_argument("--no-run", action="store_true",
                   help="with --learner: score and table the records there are, run none")
    s.set_defaults(func=cmd_solver_iterations)

    s = sub.add_parser(
        "ppo-cost", help="one residual-PPO run's cost per task x engine, projected to a budget",
        description="What one residual-PPO run costs per task and engine: a real run at --steps "
                    "env steps (as `benchmark run TASK residual-ppo` does), its rates from the "
                    "record, projected to --budget env steps.")
    s.add_argument("--tasks", nargs="+", default=list(HAND_TASKS))
    s.add_argument("--engines", nargs="+", choices=ENGINES, default=["sapien", "pybullet"])
    s.add_argument("--steps", type=positive_int, default=20_000,
                   help="env steps of each measured run")
    s.add_argument("--budget", type=positive_int, default=200_000, help="env steps to project to")
    s.add_argument("--workers", type=positive_int, nargs="+", default=[2])
    s.add_argument("--seed", type=non_negative_int, default=100)
    s.add_argument("--out", default="runs/ppo_cost", help="work dirs of the runs")
    s.add_argument("--json", metavar="FILE", help="append each measurement here (JSON lines)")
    s.add_argument("--split", action="store_true",
                   help="instead: one run per task x engine in one process (workers 0) with its "
                        "time split into physics, env overhead, prior and sigma, policy "
                        "inference, PPO update, evaluations, setup, and the floor on 2 cores")
    s.add_argument("--set", action="append", metavar="SECTION.FIELD=VALUE",
                   help="with --split: an override of the measured cell (repeatable), e.g. "
                        "task.sapien_solver_iterations=4 for the after of a before/after")
    s.set_defaults(func=cmd_ppo_cost)
