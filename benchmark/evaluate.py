"""``benchmark eval``: score a saved or user-written policy under the protocol, as a record.

Two kinds of policy:

- **a checkpoint directory** written by a learner's run (``OUT/.work/...``; ``benchmark run``
  prints it and the record's ``extra.checkpoint`` names it), or the record itself: its
  ``policy.json`` names a policy class of ``resbench.baselines.methods.POLICY_LOADERS``, whose
  loader rebuilds the policy from safetensors + JSON (nothing is unpickled);
- **``module:attr``**, a user's Python factory: ``attr(env)`` is called once with a fresh env
  of the task (gymnasium API) and returns ``policy(obs, step) -> action``.

The policy is scored by the same function as every method (``runner.score_policy``) on the
protocol's evaluation set of each seed, on the engine asked for — which may differ from the one it
was trained on (cross-engine evaluation). The record's method name is ``--name`` or, for a
checkpoint, ``<method>@<trained engine>``; its method config holds the policy's identity (the
weights' SHA-256 or the factory's source hash), so another policy never reuses the record.
"""

from __future__ import annotations

import hashlib
import importlib
import inspect
import json
import re
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from resbench.cell import (Cell, CellError, ResolvedCell, check_placement, resolve_protocol,
                           resolved_task)
from resbench.results.records import RecordError, load_record

NAME_RE = re.compile(r"^[a-z0-9][a-z0-9@._+-]{0,79}$")
_FACTORY_RE = re.compile(r"^[A-Za-z_]\w*(\.[A-Za-z_]\w*)*:[A-Za-z_]\w*$")


class PolicyError(ValueError):
    """A ``--policy`` that cannot be loaded: what was wrong and what is expected."""


@dataclass(frozen=True)
class PolicyRef:
    """A policy to evaluate, located but not loaded."""

    kind: str
    """``checkpoint`` or ``factory``."""
    ref: str
    """The checkpoint directory, or ``module:attr``."""
    identity: dict
    """What the record's method config stores (hashes, provenance)."""
    default_name: str
    """Method name of the record unless ``--name`` is given."""


def checkpoint_of_record(path: Path, flag: str) -> Path:
    """The saved-policy directory a learner's record names (``extra.checkpoint``);
    ``PolicyError`` (message starting with ``flag``) if the record is invalid or names none."""
    try:
        rec = load_record(path)
    except RecordError as e:
        raise PolicyError(f"{flag} {path}: {e}") from None
    ckpt = (rec.get("extra") or {}).get("checkpoint")
    if not ckpt:
        raise PolicyError(f"{flag} {path}: this record names no saved policy (fixed methods, "
                          f"and runs without --out, save none)")
    return Path(ckpt)


def locate_policy(text: str) -> PolicyRef:
    """Find ``--policy TEXT`` (a checkpoint dir, a record of a learner's run, or module:attr)."""
    path = Path(text)
    if path.suffix == ".json" and path.is_file():
        path = checkpoint_of_record(path, "--policy")
    if path.is_dir():
        from resbench.baselines.methods import POLICY_LOADERS
        from resbench.runner import POLICY_SIDECAR
        side = path / POLICY_SIDECAR
        try:
            meta = json.loads(side.read_text())
        except (OSError, json.JSONDecodeError) as e:
            raise PolicyError(f"--policy {text}: no readable {POLICY_SIDECAR} in {path} ({e}); "
                              f"pass the checkpoint directory a training run printed") from None
        cls = meta.get("policy_class") if isinstance(meta, dict) else None
        if cls not in POLICY_LOADERS:
            raise PolicyError(f"--policy {text}: policy class {cls!r} is not registered; "
                              f"known classes: {', '.join(sorted(POLICY_LOADERS))}")
        weights = sorted(path.glob("*.safetensors"))
        digest = hashlib.sha256(b"".join(p.read_bytes() for p in weights)).hexdigest()
        return PolicyRef("checkpoint", str(path), {
            "kind": "checkpoint", "policy_class": cls, "weights_sha256": digest,
            "trained": {k: meta.get(k) for k in ("method", "task", "trained_on", "seed",
                                                  "train_episodes", "spec_hash")}},
            # an intermediate checkpoint's policy.json has no run provenance (the runner adds
            # it to the final policy's only): its class and the weights' hash name it
            f"{meta.get('method')}@{meta.get('trained_on')}" if meta.get("method") else
            f"{cls}-checkpoint.{digest[:12]}")
    if _FACTORY_RE.match(text):
        module, attr = text.split(":")
        try:
            mod = importlib.import_module(module)
        except ImportError as e:
            raise PolicyError(f"--policy {text}: cannot import {module!r} ({e}); is it on "
                              f"PYTHONPATH?") from None
        fn = getattr(mod, attr, None)
        if not callable(fn):
            raise PolicyError(f"--policy {text}: {module} has no callable {attr!r}")
        try:
            src = inspect.getsource(mod)
        except (OSError, TypeError):
            src = ""
        return PolicyRef("factory", text, {
            "kind": "factory", "ref": text,
            "source_sha256": hashlib.sha256(src.encode()).hexdigest()},
            f"policy-{module.replace('_', '-').lower()}.{attr.replace('_', '-').lower()}")
    raise PolicyError(f"--policy {text!r}: not a checkpoint directory, a record file or "
                      f"module:attr (e.g. runs/.work/<cell>, or mypkg.policies:make_policy)")


def resolve_eval_cell(task: str, backend: str, seed: int, ref: PolicyRef, name: str | None,
                      overrides: dict) -> ResolvedCell:
    """The resolved cell of evaluating ``ref`` (budget 0; ``overrides``: task and protocol)."""
    from resbench.tasks.registry import resolve

    spec = resolve(task)
    check_placement(spec, backend, seed)
    unknown = sorted(set(overrides) - {"task", "protocol"})
    if unknown:
        raise CellError(f"--set {unknown[0]}.*: eval takes task and protocol overrides only "
                        f"(the policy is fixed)")
    label = name or ref.default_name
    if not NAME_RE.match(label):
        raise CellError(f"--name {label!r}: use lowercase letters, digits and . _ + - @ "
                        f"(at most 80 characters)")
    task_block = resolved_task(spec, overrides.get("task"))
    protocol = resolve_protocol(overrides.get("protocol"))
    cell = Cell(task=spec.id, method=label, backend=backend, seed=seed, train_episodes=0,
                overrides={k: v for k, v in overrides.items() if v})
    return ResolvedCell(
        cell=cell,
        task=task_block,
        method={"name": label, "entry_point": f"policy:{ref.kind}", "learns": False,
                "config": {"policy": ref.identity}},
        protocol=protocol.to_dict())


def load(ref: PolicyRef, rc: ResolvedCell, make_env: Callable) -> Callable:
    """The policy of ``ref`` for the task of ``rc``."""
    from resbench.runner import build_task_config
    if ref.kind == "checkpoint":
        from resbench.baselines.methods import POLICY_LOADERS
        from resbench.datasets import demos_for
        from resbench.core.entry_points import load_entry_point
        spec, cfg = build_task_config(rc)
        meta = json.loads((Path(ref.ref) / "policy.json").read_text())
        train_cfg = meta.get("task_config")
        # The ProMP is refitted from the training task's demonstrations (engine-independent).
        demo_cfg = cfg
        if train_cfg is not None:
            from resbench.core.config import apply_overrides
            demo_cfg = apply_overrides(type(cfg)(), train_cfg, "trained task config")
        loader = load_entry_point(POLICY_LOADERS[ref.identity["policy_class"]])
        try:
            policy, _ = loader(Path(ref.ref), lambda n, s: demos_for(spec, demo_cfg, n, s),
                               cfg.episode_steps)
        except ValueError as e:
            raise PolicyError(f"--policy {ref.ref}: {e}") from None
        return policy
    module, attr = ref.ref.split(":")
    env = make_env()
    try:
        policy = getattr(importlib.import_module(module), attr)(env)
    finally:
        env.close()
    if not callable(policy):
        raise PolicyError(f"--policy {ref.ref}: the factory returned {type(policy).__name__}, "
                          f"not a callable policy(obs, step) -> action")
    return policy


def run_eval(rc: ResolvedCell, ref: PolicyRef, progress=None, workers: int = 0) -> dict:
    """Load the policy and score it under the protocol: the record of ``rc``. ``workers >= 1``
    runs the episodes of a stateless policy over that many worker processes
    (``resbench.runner.score_policy``; the same outcomes)."""
    from resbench.runner import make_env_factory, score_policy
    t0 = time.perf_counter()
    make_env = make_env_factory(rc)
    policy = load(ref, rc, make_env)
    return score_policy(rc, policy, [], {"policy": ref.ref}, make_env, t0, progress,
                        workers=workers)
