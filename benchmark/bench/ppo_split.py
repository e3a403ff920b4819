"""``benchmark bench ppo-cost --split``: where the time of one residual-PPO run goes.

One real cell (``residual-ppo``, default config but ``workers = 0``: every env, the prior and
the update in this one process, so each part's time is that part's CPU time on one core and
nothing overlaps) runs under timers that wrap, for the measurement only and on their classes,
the calls each part is made of:

- **physics**: the engine's ``step`` and ``torque_loop`` (both engines' classes, from
  ``tasks.sim.engine_class``);
- **env overhead**: ``TaskEnv.step`` and ``TaskEnv.reset`` less the physics inside them
  (actions, control law, evaluation, reward, observation);
- **prior and σ(s)**: the residual env's ``_augment`` (the BC prior's batched forward pass and
  the demonstration distance, every step);
- **policy inference**: rsl_rl PPO's ``act`` (the actor and critic in the rollout);
- **PPO update**: the algorithm's ``update`` (epochs × minibatches, backward passes);
- **evaluations**: the curve and checkpoint evaluations inside training (``_evaluate``, with
  the physics and env work they do) and the final 50-episode score after it;
- **setup**: the prior's training and the envs' construction (the run's wall time less the
  rest); **other**: the rollout's remaining Python (rsl_rl's storage, the vector env).

The wrappers add one ``perf_counter`` pair per call (a few µs on calls of 0.1–10 ms). The
production run (2 worker processes) overlaps physics on both cores; the floor of its wall time
is what cannot be split: ``(physics + env overhead) / 2`` for the envs on two cores, plus what
the main process does while the workers wait (prior, inference, update) unless that overlaps
too — the printed floor does this arithmetic on the measured parts.
"""

from __future__ import annotations

import contextlib
import math
import time
from pathlib import Path
from typing import Iterator

PARTS = ("physics", "env_overhead", "prior_and_sigma", "policy_inference", "ppo_update",
         "evaluations", "setup", "other")


class _Clock:
    """Seconds per label, charged to the phase the call is in: ``rollout`` (inside rsl_rl's
    ``learn``: the PPO iterations), ``eval`` (inside the method's ``_evaluate``) or
    ``outside`` (setup and the final score); and each phase's own wall time."""

    def __init__(self) -> None:
        self.books: dict[str, dict[str, float]] = {"rollout": {}, "eval": {}, "outside": {}}
        self.phase = ["outside"]
        self.walls: dict[str, float] = {}

    def add(self, label: str, dt: float) -> None:
        book = self.books[self.phase[-1]]
        book[label] = book.get(label, 0.0) + dt


def _wrap(cls: type, name: str, label: str, clock: _Clock, phase: str | None = None):
    """Replace ``cls.name`` (its own definition, or the inherited one) by a timed call; return
    the restore function. ``phase``: the call and everything inside it are in that phase, and
    its wall time is added to ``clock.walls[phase]`` (not to a label)."""
    had_own = name in cls.__dict__
    original = getattr(cls, name)

    def timed(*args, **kwargs):
        if phase:
            clock.phase.append(phase)
        t0 = time.perf_counter()
        try:
            return original(*args, **kwargs)
        finally:
            dt = time.perf_counter() - t0
            if phase:
                clock.phase.pop()
                clock.walls[phase] = clock.walls.get(phase, 0.0) + dt
            else:
                clock.add(label, dt)
    timed.__wrapped__ = original
    setattr(cls, name, timed)

    def restore():
        if had_own:
            setattr(cls, name, original)
        else:
            delattr(cls, name)
    return restore


@contextlib.contextmanager
def timers(engine: str) -> Iterator[_Clock]:
    """The wrappers of the module docstring on ``engine``'s classes, removed on exit."""
    from rsl_rl.algorithms import PPO
    from rsl_rl.runners import OnPolicyRunner

    from resbench.baselines.ppo.algorithm import UncertaintyLossPPO
    from resbench.baselines.ppo.method import ResidualPpoMethod
    from resbench.baselines.residual.bc_composition import ResidualVecEnv
    from resbench.tasks.env import TaskEnv
    from resbench.tasks.sim import engine_class
    clock = _Clock()
    eng = engine_class(engine)
    targets = [(eng, "step", "physics"), (TaskEnv, "step", "env"), (TaskEnv, "reset", "env"),
               (ResidualVecEnv, "_augment", "prior_and_sigma"),
               (PPO, "act", "policy_inference"), (PPO, "update", "ppo_update")]
    if "torque_loop" in eng.__dict__:
        targets.append((eng, "torque_loop", "physics"))
    if "update" in UncertaintyLossPPO.__dict__:
        targets.append((UncertaintyLossPPO, "update", "ppo_update"))
    restores = [_wrap(c, n, label, clock) for c, n, label in targets]
    restores.append(_wrap(OnPolicyRunner, "learn", "", clock, phase="rollout"))
    restores.append(_wrap(ResidualPpoMethod, "_evaluate", "", clock, phase="eval"))
    try:
        yield clock
    finally:
        for r in reversed(restores):
            r()


def split_of(clock: _Clock, rec: dict, total_s: float) -> dict:
    """The parts (``PARTS``, seconds) of a run from its timers, its record and its wall time
    with the final score (``total_s``)."""
    r = clock.books["rollout"]
    physics, env = r.get("physics", 0.0), r.get("env", 0.0)
    rollout, in_eval = clock.walls.get("rollout", 0.0), clock.walls.get("eval", 0.0)
    final_eval = total_s - rec["extra"]["wall_time_s"]
    parts = {"physics": physics, "env_overhead": env - physics,
             "prior_and_sigma": r.get("prior_and_sigma", 0.0),
             "policy_inference": r.get("policy_inference", 0.0),
             "ppo_update": r.get("ppo_update", 0.0),
             "evaluations": in_eval + final_eval}
    parts["other"] = rollout - sum(parts[k] for k in ("physics", "env_overhead",
                                                       "prior_and_sigma", "policy_inference",
                                                       "ppo_update"))
    parts["setup"] = total_s - rollout - parts["evaluations"]
    return parts


def floor_s(parts: dict, cores: int = 2) -> dict:
    """The arithmetic of the module docstring on measured ``parts``: the envs' work spread over
    ``cores``, the main process's work (prior, inference, update, other) added whole (today's
    design: the workers wait while it runs) or overlapped (a design where it runs beside them:
    the larger of the two), and the evaluations spread over ``cores``."""
    envs = (parts["physics"] + parts["env_overhead"]) / cores
    main = parts["prior_and_sigma"] + parts["policy_inference"] + parts["ppo_update"] + \
        parts["other"]
    evals = parts["evaluations"] / cores
    return {"serial_main_s": envs + main + evals, "overlapped_main_s": max(envs, main) + evals,
            "physics_only_s": parts["physics"] / cores}


def measure(task: str, engine: str, steps: int, seed: int, out: Path,
            overrides: dict | None = None) -> dict:
    """Run the cell (module docstring) under ``timers``; its parts, scaled to per 1k env steps
    as well, and the floor."""
    from resbench.cell import Cell, resolve_cell
    from resbench.runner import run_cell
    from resbench.tasks.env import make_task_config
    T = make_task_config(task)[1].episode_steps
    over = {"method": {"workers": 0}}
    for k, v in (overrides or {}).items():
        over[k] = {**over.get(k, {}), **v}
    rc = resolve_cell(Cell(task=task, method="residual-ppo", backend=engine, seed=seed,
                           train_episodes=math.ceil(steps / T), overrides=over))
    with timers(engine) as clock:
        t0 = time.perf_counter()
        rec = run_cell(rc, work_dir=out / f"split-{task}-{engine}")
        total = time.perf_counter() - t0
    parts = split_of(clock, rec, total)
    env_steps = rec["extra"]["env_steps"]
    return {"task": rc.cell.task, "engine": engine, "env_steps": env_steps, "total_s": total,
            "parts_s": parts, "per_1k_steps_s": {k: 1000 * v / env_steps for k, v in parts.items()
                                                if k not in ("setup", "evaluations")},
            "floor": floor_s(parts), "overrides": over}


def lines(r: dict) -> list[str]:
    """The printed split: one row per part, seconds and share of the run."""
    total = r["total_s"]
    out = [f"{r['task']} on {r['engine']}, {r['env_steps']} env steps, one process "
           f"({total:.0f} s):", "| part | s | share |", "|---|---:|---:|"]
    for k in PARTS:
        v = r["parts_s"][k]
        out.append(f"| {k.replace('_', ' ')} | {v:.1f} | {v / total:.0%} |")
    f = r["floor"]
    out.append(f"floor on 2 cores: {f['serial_main_s']:.0f} s with the main process's work "
               f"serial (today), {f['overlapped_main_s']:.0f} s overlapped, physics alone "
               f"{f['physics_only_s']:.0f} s")
    return out
