"""Residual SAC's files: the checkpoint a run resumes from, and the saved policy.

Checkpoint (``save_checkpoint`` / ``load_checkpoint``)
------------------------------------------------------
When ``ctx.work_dir`` is set, each curve point and the end of training write
``residual_sac-<hash>.safetensors`` (policy = actor + critic + target critic, ``log_ent_coef``,
the three Adam optimizers' tensors, the replay buffer's arrays; a new file named by the first
16 hex digits of its SHA-256) and then ``residual_sac.json`` (config, counters, curve, the
optimizers' hyper-parameters, every RNG state as JSON lists, the tensor file's name and
SHA-256). The JSON is written last and atomically, so it marks a complete checkpoint; a run
killed between the two files still has the previous checkpoint whole (its JSON names its own
tensor file), and older tensor files go only after the new JSON is in place. Nothing is pickled.
``train`` resumes from a checkpoint in ``work_dir``: it rebuilds the model from the same seed,
loads every state and continues from the checkpoint's episode; the continuation is
bit-identical to the uninterrupted run (tested), because everything a run's future depends on —
weights, optimizer moments, buffer, all four RNG streams, the counters — is restored exactly,
and the env's reset restores the engine's post-build snapshot, so an episode does not depend on
what ran before.

Saved policy (``save_policy`` / ``load_policy``)
------------------------------------------------
Each checkpoint also writes ``policy.safetensors`` (the actor alone); with the runner's
``policy.json`` beside it, ``load_policy`` rebuilds the trained policy (its test policy) from
those two files — the ProMP is refitted from the same demonstrations — for ``benchmark eval
--policy DIR`` and leaderboard artifacts (policy class ``"residual-sac"``).
"""

from __future__ import annotations

import json
import random
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
import torch
from safetensors.torch import load_file
from safetensors.torch import save as save_tensors
from stable_baselines3 import SAC

from resbench.baselines.base import Method, RunContext, check_episode_steps
from resbench.baselines.priors.nominal import fit_promp
from resbench.baselines.residual.gates import make_gate
from resbench.baselines.residual.promp_composition import ResidualComposer
from resbench.baselines.sac.actors import ActorSelection, make_test_policy
from resbench.baselines.sac.algorithm import build_model
from resbench.baselines.sac.buffers import SmdpReplayBuffer
from resbench.baselines.sac.config import TEST_ACTORS, SacConfig
from resbench.baselines.torch_state import (
    optimizer_from, optimizer_to, read_state, tensors_path, write_state)
from resbench.core.atomic import atomic_write
from resbench.core.config import apply_overrides, to_dict

POLICY_CLASS = "residual-sac"
"""``policy_class`` in the saved policy's ``policy.json`` (``POLICY_LOADERS``)."""
CHECKPOINT_JSON = "residual_sac.json"
CHECKPOINT_TENSORS = "residual_sac.safetensors"
"""The tensor file's name before it was named by its hash (still read, removed on saving)."""
_TENSORS_STEM = "residual_sac"
_CHECKPOINT_FORMAT = 3
"""3: with the tracked test actors (``ActorSelection``)."""


def _optimizers(model: SAC) -> dict[str, torch.optim.Optimizer]:
    opts = {"actor": model.actor.optimizer, "critic": model.critic.optimizer}
    if model.ent_coef_optimizer is not None:
        opts["ent_coef"] = model.ent_coef_optimizer
    return opts


def _identity(method: Method, ctx: RunContext) -> dict:
    return {"config": to_dict(method.config), "seed": ctx.seed,
            "max_episode_steps": ctx.max_episode_steps}


def save_checkpoint(work_dir: Path, method: Method, ctx: RunContext, model: SAC,
                    explore: np.random.Generator, counters, curve: list[dict],
                    selection: ActorSelection) -> None:
    """Write the tensor file, then the JSON that commits it (module docstring); ``counters``:
    the run's ``TrainCounters`` (saved as ``vars``)."""
    work_dir.mkdir(parents=True, exist_ok=True)
    tensors: dict[str, torch.Tensor] = {}
    for k, v in model.policy.state_dict().items():
        tensors[f"policy.{k}"] = v.detach().clone().contiguous()
    if model.log_ent_coef is not None:
        tensors["log_ent_coef"] = model.log_ent_coef.detach().clone().contiguous()
    opts = {name: optimizer_to(f"optim.{name}", opt, tensors)
            for name, opt in _optimizers(model).items()}
    buf: SmdpReplayBuffer = model.replay_buffer
    n = buf.buffer_size if buf.full else buf.pos
    for name in SmdpReplayBuffer.ARRAYS:
        arr = np.ascontiguousarray(getattr(buf, name)[:n])
        tensors[f"buffer.{name}"] = torch.from_numpy(arr.astype(np.float32, copy=False).copy())
    np_state = np.random.get_state()
    py_state = random.getstate()
    meta = {
        "format": _CHECKPOINT_FORMAT,
        "identity": _identity(method, ctx),
        "counters": vars(counters).copy(),
        "sb3": {"n_updates": model._n_updates, "num_timesteps": model.num_timesteps},
        "buffer": {"pos": buf.pos, "full": buf.full, "stored": n},
        "optimizers": opts,
        "rng": {
            "numpy_global": [np_state[0], np_state[1].tolist(), int(np_state[2]),
                             int(np_state[3]), float(np_state[4])],
            "python": [py_state[0], list(py_state[1]), py_state[2]],
            "torch": torch.get_rng_state().tolist(),
            "explore": explore.bit_generator.state,
        },
        "curve": curve,
        "selection": selection.state(tensors),
    }
    write_state(work_dir, _TENSORS_STEM, tensors, meta, CHECKPOINT_JSON,
                also_remove=(CHECKPOINT_TENSORS,))


def checkpoint_tensors(work_dir: Path) -> Path:
    """The tensor file that ``work_dir``'s checkpoint JSON commits (older checkpoints, without
    ``tensors_file``, used the fixed name ``CHECKPOINT_TENSORS``)."""
    return tensors_path(work_dir, json.loads((Path(work_dir) / CHECKPOINT_JSON).read_text()),
                        CHECKPOINT_TENSORS)


def load_checkpoint(work_dir: Path, method: Method, ctx: RunContext, model: SAC,
                    explore: np.random.Generator, selection: ActorSelection
                    ) -> tuple[dict, list[dict]]:
    """Restore ``model``, the RNGs, ``explore`` and ``selection`` in place; return the counters
    (the ``TrainCounters`` fields, as saved) and the curve.
    Raises ``ValueError`` if the checkpoint belongs to another configuration."""
    meta = json.loads((work_dir / CHECKPOINT_JSON).read_text())
    if meta.get("format") != _CHECKPOINT_FORMAT:
        raise ValueError(f"{work_dir / CHECKPOINT_JSON}: checkpoint format {meta.get('format')!r}"
                         f", expected {_CHECKPOINT_FORMAT}; use a fresh work_dir")
    if meta["identity"] != _identity(method, ctx):
        raise ValueError(f"the checkpoint in {work_dir} was written by another configuration or "
                         f"seed ({meta['identity']}); delete it or use another work_dir")
    tensors = read_state(work_dir, meta, CHECKPOINT_JSON,
                         f"delete {CHECKPOINT_JSON} to restart the run", CHECKPOINT_TENSORS)
    model.policy.load_state_dict({k[len("policy."):]: v for k, v in tensors.items()
                                  if k.startswith("policy.")})
    if model.log_ent_coef is not None:
        with torch.no_grad():
            model.log_ent_coef.copy_(tensors["log_ent_coef"])
    for name, opt in _optimizers(model).items():
        opt.load_state_dict(optimizer_from(meta["optimizers"][name], tensors))
    buf: SmdpReplayBuffer = model.replay_buffer
    n = meta["buffer"]["stored"]
    for name in SmdpReplayBuffer.ARRAYS:
        arr = getattr(buf, name)
        arr[:n] = tensors[f"buffer.{name}"].numpy().astype(arr.dtype)
    buf.pos, buf.full = meta["buffer"]["pos"], meta["buffer"]["full"]
    model._n_updates = meta["sb3"]["n_updates"]
    model.num_timesteps = meta["sb3"]["num_timesteps"]
    rng = meta["rng"]
    s = rng["numpy_global"]
    np.random.set_state((s[0], np.array(s[1], dtype=np.uint32), s[2], s[3], s[4]))
    random.setstate((rng["python"][0], tuple(rng["python"][1]), rng["python"][2]))
    torch.set_rng_state(torch.tensor(rng["torch"], dtype=torch.uint8))
    explore.bit_generator.state = rng["explore"]
    selection.restore(meta["selection"], tensors)
    return meta["counters"], meta["curve"]


@dataclass
class _DemoSource:
    """What ``fit_promp`` reads of a ``RunContext``: the task's demonstrations."""

    demos: Callable[[int, int], np.ndarray]


POLICY_TENSORS = "policy.safetensors"
"""The saved policy alone (the actor's weights): what ``benchmark eval`` and a leaderboard
artifact need, without the training state (critics, optimizers, replay buffer, RNGs)."""


def actor_file(name: str) -> str:
    """The file ``save_policy`` writes the ``test_actor`` candidate ``name`` to."""
    if name not in TEST_ACTORS:
        raise ValueError(f"unknown test actor {name!r}; expected one of {', '.join(TEST_ACTORS)}")
    return f"actor-{name}.safetensors"


def save_policy(work_dir: Path, method: Method, ctx: RunContext, model: SAC,
                selection: ActorSelection | None = None) -> Path:
    """Write the test actor's weights (``SacConfig.test_actor``) to
    ``work_dir/policy.safetensors`` and what rebuilds the policy (config, seed, episode length,
    files) to ``policy.json``, atomically, weights first; with ``selection``, each candidate
    test actor to ``actor_file(name)`` too. The runner adds the run's provenance to
    ``policy.json``."""
    work_dir = Path(work_dir)

    def weights(module) -> bytes:
        return save_tensors({k: v.detach().clone().contiguous()
                             for k, v in module.state_dict().items()})
    chosen = model.actor
    if selection is not None:
        chosen = selection.actor(method.config.test_actor)
        for name in TEST_ACTORS:
            with atomic_write(work_dir / actor_file(name), "wb") as f:
                f.write(weights(selection.actor(name)))
    with atomic_write(work_dir / POLICY_TENSORS, "wb") as f:
        f.write(weights(chosen))
    with atomic_write(work_dir / "policy.json") as f:
        json.dump({"format": 1, "policy_class": method.policy_class,
                   "config": to_dict(method.config), "seed": ctx.seed,
                   "max_episode_steps": ctx.max_episode_steps, "files": [POLICY_TENSORS]}, f)
    return work_dir / POLICY_TENSORS


def load_policy(work_dir: Path, demos: Callable[[int, int], np.ndarray],
                max_episode_steps: int) -> tuple[Callable[[np.ndarray, int], np.ndarray], dict]:
    """The residual policy saved in ``work_dir`` (with its config's test policy) and its identity.

    Reads only ``policy.json`` (``save_policy``: the method config, the seed and the episode
    length of training) and ``policy.safetensors`` (the actor's weights);
    ``demos(n, seed)`` gives the task's demonstrations (the ProMP is refitted from them, as in
    training). Raises ``ValueError`` if a file is missing or damaged, or if the episode length
    differs from training's.
    """
    work_dir = Path(work_dir)
    jpath, tpath = work_dir / "policy.json", work_dir / POLICY_TENSORS
    try:
        meta = json.loads(jpath.read_text())
        tensors = load_file(str(tpath))
    except (OSError, json.JSONDecodeError, Exception) as e:  # safetensors raises its own errors
        raise ValueError(f"{work_dir} holds no readable residual-SAC policy ({type(e).__name__}: "
                         f"{e}); pass the directory a training run printed (OUT/.work/...)") \
            from None
    if not isinstance(meta, dict) or meta.get("policy_class") != POLICY_CLASS:
        raise ValueError(f"{jpath}: not a {POLICY_CLASS} policy")
    check_episode_steps(meta, max_episode_steps, work_dir)
    config = meta.get("config")
    if isinstance(config, dict):
        # a policy saved before ``test_policy`` existed was scored with its mean action, one
        # saved before ``test_actor`` existed holds the last actor's weights, and one saved
        # before ``residual_axes`` existed acts on the whole pose
        config = {"test_policy": "mean", "test_actor": "last", "residual_axes": "pose", **config}
    c = apply_overrides(SacConfig(), config, "policy config")
    model = build_model(c, int(meta["seed"]))
    try:
        model.actor.load_state_dict(tensors)
    except RuntimeError as e:
        raise ValueError(f"{tpath}: the weights do not fit the policy's network ({e})") from None
    promp = fit_promp(_DemoSource(demos), c.demos, c.promp)
    gate = make_gate(c.gate, promp, max_episode_steps, radius=c.gate_radius, eps=c.gate_eps)
    composer = ResidualComposer(promp, gate, c.scale, max_episode_steps, c.last_action_feature,
                                c.increment)
    return make_test_policy(model, composer, c.test_policy, int(meta["seed"]), axes=c.axes), {
        "class": POLICY_CLASS, "seed": meta["seed"], "config": meta["config"]}
