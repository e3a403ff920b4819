"""The ``benchmark`` command line (also ``python -m resbench``).

Library code raises; only this module turns errors into messages and exit codes:
0 ok, 2 bad input (unknown task / method / engine, bad option or config), 130 interrupted;
an error inside a run propagates (Python's exit code 1). ``benchmark sweep run`` returns the
number of failed cells instead (see ``resbench.sweep``).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

EXIT_OK, EXIT_USAGE = 0, 2


class UsageError(ValueError):
    """Bad command-line input."""


def _parse_overrides(items: list[str]) -> dict:
    """``["task.clearance=0.003", "method.demos.n=10"]`` → nested override dict (JSON values)."""
    out: dict = {}
    for item in items or []:
        key, sep, raw = item.partition("=")
        parts = key.split(".")
        if not sep or len(parts) < 2 or parts[0] not in ("task", "method") or not all(parts):
            raise UsageError(f"--set {item!r}: expected task.FIELD=VALUE or method.FIELD=VALUE "
                             f"(nested fields with dots, VALUE as JSON, e.g. task.clearance=0.003)")
        try:
            value = json.loads(raw)
        except json.JSONDecodeError:
            value = raw  # a bare string
        d = out
        for p in parts[:-1]:
            d = d.setdefault(p, {})
        d[parts[-1]] = value
    return out


class _Progress:
    """A tqdm bar on a terminal, plain lines otherwise."""

    def __init__(self, label: str):
        self.label = label
        self.bar = None
        self.tty = sys.stderr.isatty()

    def __call__(self, done: int, total: int, msg: str) -> None:
        if self.tty:
            if self.bar is None:
                from tqdm import tqdm
                self.bar = tqdm(total=total, desc=self.label, unit="ep", leave=False)
            self.bar.n = done
            self.bar.set_postfix_str(msg)
            self.bar.refresh()
        else:
            print(f"{self.label}: {done}/{total} {msg}", file=sys.stderr, flush=True)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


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


def _summary_table(rows: list[dict]) -> str:
    extra = [k for k in ("final_lateral_mm", "final_depth_mm")
             if all(k in e for r in rows for e in r["episodes"])]
    head = ("| seed | episodes | success | mean final pos err (mm) | mean final ori err (deg) | "
            + "".join(f"mean {k[6:].replace('_mm', '')} (mm) | " for k in extra) + "wall (s) |")
    lines = [head, "|" + "---:|" * (6 + len(extra))]
    for r in rows:
        eps = r["episodes"]

        def avg(key):
            return sum(e[key] for e in eps) / len(eps)
        cols = [str(r["cell"]["seed"]), str(len(eps)), f"{100 * r['success_rate']:.0f}%",
                f"{avg('final_pos_error_mm'):.1f}", f"{avg('final_ori_error_deg'):.2f}"]
        cols += [f"{avg(k):.1f}" for k in extra] + [f"{r['wall_time_s']:.0f}"]
        lines.append("| " + " | ".join(cols) + " |")
    return "\n".join(lines)


def cmd_run(args) -> int:
    from resbench.records import Cell, RecordError, load_record, record_path, write_json_atomic
    from resbench.runner import check_cell, run_cell
    overrides = _parse_overrides(args.set)
    records = []
    out = Path(args.out)
    for seed in args.seeds:
        cell = check_cell(Cell(task=args.task, method=args.method, backend=args.backend,
                               seed=seed, episodes=args.episodes, overrides=overrides))
        path = record_path(out, cell)
        if path.exists() and not args.force and not args.video:
            try:
                rec = load_record(path)
                if rec["status"] == "ok":
                    print(f"seed {seed}: record exists, skipped ({path}); --force reruns it",
                          file=sys.stderr)
                    records.append(rec)
                    continue
            except RecordError as e:
                print(f"seed {seed}: {e}; rerunning", file=sys.stderr)
        progress = _Progress(f"{cell.method} {cell.backend} seed {seed}")
        try:
            rec = run_cell(cell, work_dir=out / ".work" / cell.key, progress=progress,
                           keep_policy=bool(args.video))
        finally:
            progress.close()
        policy = rec.pop("_policy", None)
        write_json_atomic(path, rec)
        print(f"seed {seed}: success {100 * rec['success_rate']:.0f}% -> {path}", file=sys.stderr)
        records.append(rec)
        if args.video and policy is not None and seed == args.seeds[0]:
            _write_video(args.video, cell, policy)
    print(f"\n{records[0]['task']['id']} / {args.method} / {args.backend}")
    print(_summary_table(records))
    if len(records) > 1:
        rates = [r["success_rate"] for r in records]
        print(f"\nsuccess rate over {len(rates)} seeds: mean {100 * sum(rates) / len(rates):.1f}%")
    return EXIT_OK


def _write_video(path: str, cell, policy) -> None:
    from resbench.tasks.env import TaskEnv
    from resbench.tasks.sim import RenderUnavailable
    from resbench.video import record_episode
    env = TaskEnv(cell.task, cell.backend, cell.overrides.get("task", {}),
                  render_mode="rgb_array")
    try:
        record_episode(env, policy, seed=cell.seed, path=Path(path))
        print(f"video -> {path}", file=sys.stderr)
    except RenderUnavailable as e:
        print(f"no video: {e}", file=sys.stderr)
    finally:
        env.close()


def cmd_demos(args) -> int:
    from resbench.datasets import demo_metadata, save_demos
    from resbench.tasks.env import make_task
    from resbench.tasks.registry import load_entry_point
    spec, task = make_task(args.task, _parse_overrides(args.set).get("task"))
    demos = load_entry_point(spec.demos_entry_point)(task.config, args.n, args.seed)
    stem = Path(args.out) / f"{spec.id}-n{args.n}-seed{args.seed}"
    npz, meta = save_demos(stem, demos, demo_metadata(spec, task.config, args.n, args.seed))
    print(f"{args.n} demonstrations of {spec.id}, shape {demos.shape} -> {npz}, {meta}")
    return EXIT_OK


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="benchmark", description="ResBench: residual-RL benchmark")
    sub = p.add_subparsers(dest="command", required=True)

    s = sub.add_parser("list", help="tasks and methods (imports no physics engine)")
    s.set_defaults(func=cmd_list)

    s = sub.add_parser("run", help="run a method on a task, one record per seed")
    s.add_argument("task", help="task id or alias, e.g. block-insertion")
    s.add_argument("method", help="method name, e.g. promp")
    s.add_argument("--backend", default="pybullet", help="physics engine: pybullet or sapien")
    s.add_argument("--seeds", type=int, nargs="+", default=[0])
    s.add_argument("--episodes", type=int, default=20,
                   help="evaluation episodes (fixed methods) or training episodes (learners)")
    s.add_argument("--out", default="runs", help="directory of result records")
    s.add_argument("--set", action="append", metavar="SECTION.FIELD=VALUE",
                   help="config override, e.g. task.clearance=0.003 (repeatable)")
    s.add_argument("--force", action="store_true", help="rerun seeds that have a valid record")
    s.add_argument("--video", metavar="PATH.mp4", help="also record one episode as MP4")
    s.set_defaults(func=cmd_run)

    s = sub.add_parser("demos", help="write a task's scripted demonstrations (npz + json)")
    s.add_argument("task")
    s.add_argument("--n", type=int, default=20)
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--out", default="runs/demos")
    s.add_argument("--set", action="append", metavar="task.FIELD=VALUE")
    s.set_defaults(func=cmd_demos)

    s = sub.add_parser("table", help="scored table (IQM, 95% CI, PoI) from result records")
    s.add_argument("root", nargs="?", default="runs", help="directory of result records")
    s.add_argument("--budgets", type=int, nargs="+", default=[10, 20, 30, 40, 50],
                   help="training-episode budgets (columns)")
    s.add_argument("--baseline", default="promp", help="method the PoI compares against")
    s.add_argument("--csv", metavar="PATH", help="also write the table as CSV")
    s.add_argument("--json", metavar="PATH", help="also write the table as JSON")
    s.add_argument("--seed", type=int, default=0, help="root seed of the bootstrap")
    s.set_defaults(func=cmd_table)

    s = sub.add_parser("plot", help="learning curves (PNG) from result records")
    s.add_argument("root", nargs="?", default="runs")
    s.add_argument("--out", default="runs/curves.png")
    s.set_defaults(func=cmd_plot)

    from resbench.sweep import add_sweep_parser
    from resbench.tasks.registry import resolve
    add_sweep_parser(sub, resolve=lambda t: resolve(t).id)
    return p


def _records(root: str) -> list[dict]:
    from resbench.tables import load_cells
    records, skipped = load_cells(root)
    for path, reason in skipped:
        print(f"skipped {path}: {reason}", file=sys.stderr)
    if not records:
        raise UsageError(f"no valid result records under {root}; run `benchmark run` first")
    return records


def cmd_table(args) -> int:
    from resbench.tables import score_table, to_markdown, write_csv, write_json
    rows = score_table(_records(args.root), budgets=tuple(args.budgets),
                       baseline=args.baseline, rng_seed=args.seed)
    print(to_markdown(rows))
    if args.csv:
        print(f"csv -> {write_csv(rows, args.csv)}", file=sys.stderr)
    if args.json:
        print(f"json -> {write_json(rows, args.json)}", file=sys.stderr)
    return EXIT_OK


def cmd_plot(args) -> int:
    from resbench.plot import plot_curves
    print(f"plot -> {plot_curves(_records(args.root), args.out)}")
    return EXIT_OK


def main(argv: list[str] | None = None) -> int:
    from resbench.baselines.methods import UnknownMethodError
    from resbench.records import RecordError
    from resbench.tasks.config import ConfigError
    from resbench.tasks.registry import UnknownTaskError
    from resbench.tasks.sim import UnknownEngineError
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except (UnknownTaskError, UnknownMethodError, UnknownEngineError, ConfigError,
            UsageError, RecordError) as e:
        print(f"benchmark: error: {e}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("benchmark: interrupted; finished records are kept, rerun to resume",
              file=sys.stderr)
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
