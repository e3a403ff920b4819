"""Residual PPO's files: the resume state of a run, and the saved policy.

Resume (``save_resume`` / ``load_resume``)
------------------------------------------
With a ``work_dir``, every ``RESUME_EVERY`` iterations (``resbench.baselines.ppo.method``;
before that iteration's update) the run writes ``work_dir/resume/ppo_state-<hash>.safetensors``
(actor, critic, Adam moments, torch's generator; a new file each time, the previous one deleted
after) and then ``ppo_state.json`` (iteration, learning rate, curve, checkpoints and evaluations
so far, timers, the identity it belongs to, the tensor file's name and SHA-256, and the vector
env's state: per env its episode counter, the current episode's seed, return and actions). The
JSON is written last and atomically, so a run killed while saving keeps the previous state whole;
nothing is pickled. ``train`` finding one of the same identity retrains the prior
(deterministic), restores everything and replays each env's in-flight episode from its seed with
its actions (the envs are deterministic given both), so the continuation is the uninterrupted
run, bit for bit (tested); the record says ``resumed_from_iteration``.

Saved policy (``save_policy`` / ``load_policy``)
------------------------------------------------
``directory/prior/`` (the BC prior, ``save_bc``), ``policy.safetensors`` (the actor's state) and
``policy.json`` (policy class ``"residual-ppo"``), from which ``load_policy`` rebuilds the
deterministic composed policy for ``benchmark eval --policy DIR`` and leaderboard artifacts.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Callable

import numpy as np
import torch
from rsl_rl.models import MLPModel
from rsl_rl.runners import OnPolicyRunner
from safetensors.torch import load as load_tensors
from safetensors.torch import save as save_tensors
from tensordict import TensorDict

from resbench.baselines.base import Method, RunContext, check_episode_steps
from resbench.baselines.envs.rsl_vec_env import TaskVecEnv
from resbench.baselines.ppo.config import ResidualPpoConfig
from resbench.baselines.ppo.runner import actor_cfg
from resbench.baselines.priors.bc_checkpoint import load_bc, save_bc
from resbench.baselines.priors.bc_policy import BcPolicy
from resbench.baselines.residual.bc_composition import ResidualPolicy, ResidualVecEnv
from resbench.baselines.torch_state import optimizer_from, optimizer_to, read_state, write_state
from resbench.core.atomic import atomic_write
from resbench.core.config import apply_overrides, to_dict

POLICY_CLASS = "residual-ppo"
"""``policy_class`` in the saved policy's ``policy.json`` (``POLICY_LOADERS``)."""
POLICY_TENSORS = "policy.safetensors"
POLICY_JSON = "policy.json"
RESUME_DIR, RESUME_TENSORS, RESUME_JSON = "resume", "ppo_state.safetensors", "ppo_state.json"
_RESUME_FORMAT = 1


def save_resume(directory: Path, identity: dict, runner: OnPolicyRunner, inner: TaskVecEnv,
                venv: ResidualVecEnv, loop: dict) -> None:
    """The run's state before iteration ``loop["iteration"]``'s update (module docstring):
    the tensors, then the JSON that commits them."""
    directory.mkdir(parents=True, exist_ok=True)
    alg = runner.alg
    tensors = {f"actor.{k}": v.detach().clone().contiguous()
               for k, v in alg.actor.state_dict().items()}
    tensors.update({f"critic.{k}": v.detach().clone().contiguous()
                    for k, v in alg.critic.state_dict().items()})
    tensors["rng.torch"] = torch.get_rng_state().clone()
    optim = optimizer_to("optim", alg.optimizer, tensors)
    # a new tensor file named by its hash, then the JSON that commits it (kill-safe)
    write_state(directory, RESUME_TENSORS.removesuffix(".safetensors"), tensors,
                {"format": _RESUME_FORMAT, "identity": identity, "loop": loop,
                 "learning_rate": alg.learning_rate, "optimizer": optim,
                 "env": inner.state(), "bonus_sum": venv.bonus_sum,
                 "clip_counts": venv.clip_counts}, RESUME_JSON)


def load_resume(directory: Path, identity: dict, runner: OnPolicyRunner, inner: TaskVecEnv,
                venv: ResidualVecEnv) -> dict:
    """Restore ``runner``, torch's generator and the envs from ``directory`` in place; return
    the loop's state. ``ValueError`` for another run's state or a damaged file."""
    meta = json.loads((directory / RESUME_JSON).read_text())
    if meta.get("format") != _RESUME_FORMAT:
        raise ValueError(f"{directory / RESUME_JSON}: resume format {meta.get('format')!r}, "
                         f"expected {_RESUME_FORMAT}; delete {directory} to restart the run")
    if meta["identity"] != json.loads(json.dumps(identity)):
        raise ValueError(f"the resume state in {directory} belongs to another configuration, "
                         f"seed or budget; delete it (or use another work_dir) to start afresh")
    tensors = read_state(directory, meta, RESUME_JSON, f"delete {directory} to restart the run")
    alg = runner.alg
    for name, model in (("actor", alg.actor), ("critic", alg.critic)):
        model.load_state_dict({k[len(name) + 1:]: v for k, v in tensors.items()
                               if k.startswith(f"{name}.")}, strict=True)
    alg.optimizer.load_state_dict(optimizer_from(meta["optimizer"], tensors))
    alg.learning_rate = meta["learning_rate"]
    inner.restore(meta["env"])
    venv.bonus_sum = meta["bonus_sum"]
    venv.clip_counts = meta.get("clip_counts")      # None: saved before the counts existed
    venv.resync()
    torch.set_rng_state(tensors["rng.torch"])
    return meta["loop"]


def save_policy(directory: Path, method: Method, ctx: RunContext, prior: BcPolicy,
                runner: OnPolicyRunner, scale: np.ndarray) -> Path:
    """``directory/prior/`` (``save_bc``), ``policy.safetensors`` (the actor's state: weights,
    std, normalizer) and then ``policy.json`` (class, config, dims, scale, seed, episode length,
    SHA-256 of the tensors), atomically, the JSON last."""
    directory = Path(directory)
    save_bc(directory / "prior", prior, epoch=method.config.prior.bc.epochs)
    actor = runner.alg.get_policy()
    blob = save_tensors({k: v.detach().clone().contiguous() for k, v in
                         actor.state_dict().items()})
    with atomic_write(directory / POLICY_TENSORS, "wb") as f:
        f.write(blob)
    meta = {"format": 1, "policy_class": POLICY_CLASS, "config": to_dict(method.config),
            "obs_dim": actor.obs_dim, "act_dim": int(len(scale)),
            "residual_scale": [float(s) for s in scale], "seed": ctx.seed,
            "max_episode_steps": ctx.max_episode_steps, "files": [POLICY_TENSORS, "prior/"],
            "tensors_sha256": hashlib.sha256(blob).hexdigest()}
    with atomic_write(directory / POLICY_JSON) as f:
        json.dump(meta, f, indent=1, sort_keys=True)
    return directory


def load_policy(work_dir: Path, demos: Callable[[int, int], np.ndarray] | None,
                max_episode_steps: int, action_low: np.ndarray | None = None,
                action_high: np.ndarray | None = None
                ) -> tuple[Callable[[np.ndarray, int], np.ndarray], dict]:
    """The deterministic residual-PPO policy saved in ``work_dir`` and its identity
    (``POLICY_LOADERS["residual-ppo"]``). Reads only ``policy.json``, ``policy.safetensors``
    and ``prior/`` (``load_bc``); ``demos`` is not used. The residual is clipped to the prior's
    action bounds (the env's, saved with the prior) unless ``action_low/high`` are given.
    ``ValueError`` for missing or damaged files or another episode length."""
    work_dir = Path(work_dir)
    try:
        meta = json.loads((work_dir / POLICY_JSON).read_text())
        blob = (work_dir / POLICY_TENSORS).read_bytes()
    except (OSError, json.JSONDecodeError) as e:
        raise ValueError(f"{work_dir} holds no readable residual-PPO policy ({e})") from None
    if not isinstance(meta, dict) or meta.get("policy_class") != POLICY_CLASS:
        raise ValueError(f"{work_dir / POLICY_JSON}: not a {POLICY_CLASS} policy")
    if hashlib.sha256(blob).hexdigest() != meta.get("tensors_sha256"):
        raise ValueError(f"{work_dir / POLICY_TENSORS} does not match {POLICY_JSON}")
    check_episode_steps(meta, max_episode_steps, work_dir)
    cfg = apply_overrides(ResidualPpoConfig(), meta["config"], f"{work_dir / POLICY_JSON}")
    prior = load_bc(work_dir / "prior")
    obs = TensorDict({"policy": torch.zeros(1, meta["obs_dim"])}, batch_size=[1])
    cls_cfg = {k: v for k, v in actor_cfg(cfg).items() if k != "class_name"}
    actor = MLPModel(obs, {"actor": ["policy"]}, "actor", meta["act_dim"], **cls_cfg)
    try:
        actor.load_state_dict(load_tensors(blob), strict=True)
    except Exception as e:  # safetensors / load_state_dict errors
        raise ValueError(f"{work_dir / POLICY_TENSORS}: does not fit the actor ({e})") from None
    low = action_low if action_low is not None else _finite(prior.action_low)
    high = action_high if action_high is not None else _finite(prior.action_high)
    scale = np.asarray(meta["residual_scale"], dtype=np.float32)
    return ResidualPolicy(prior, actor.eval(), scale, low, high), {
        "class": POLICY_CLASS, "seed": meta["seed"], "config": meta["config"]}


def _finite(t: torch.Tensor) -> np.ndarray | None:
    """The bound ``t`` as an array, or None where it is infinite everywhere (unbounded)."""
    v = t.numpy()
    return v if np.isfinite(v).any() else None
