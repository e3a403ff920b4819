"""Builders for leaderboard tests: synthetic records, fake checkpoints, submission dicts."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Sequence

import numpy as np
from safetensors.numpy import save_file

from helpers import synthetic_record
from resbench.leaderboard.submit import build_submission, write_submission


def records(method: str, outcomes: Sequence[Sequence[int]], **kw) -> list[dict]:
    """One ok record per seed 0, 1, ... with the given per-episode outcomes; learners get a
    budget of 20 and curve points at 0 and 10."""
    learns = method != "promp"
    out = []
    for seed, succ in enumerate(outcomes):
        curve = [(0, 0.0), (10, float(succ[0]))] if learns else ()
        out.append(synthetic_record(successes=[bool(s) for s in succ], curve=curve, method=method,
                                    seed=seed, **kw))
    return out


TINY_NET = [8, 8]
"""``net_arch`` of the fake checkpoints: a residual-SAC actor of 33 features, 3 actions."""


def sac_actor_tensors(net_arch=TINY_NET, obs: int = 33, act: int = 3,
                      fill: float = 0.0) -> dict[str, np.ndarray]:
    """Tensors of SB3's SAC actor as ``resbench.baselines.sac`` saves it (``latent_pi.*``,
    ``mu``, ``log_std``), all equal to ``fill``."""
    out, prev = {}, obs
    for i, w in enumerate(net_arch):
        out[f"latent_pi.{2 * i}.weight"] = np.full((w, prev), fill, dtype=np.float32)
        out[f"latent_pi.{2 * i}.bias"] = np.full(w, fill, dtype=np.float32)
        prev = w
    for head in ("mu", "log_std"):
        out[f"{head}.weight"] = np.full((act, prev), fill, dtype=np.float32)
        out[f"{head}.bias"] = np.full(act, fill, dtype=np.float32)
    return out


def fake_checkpoint(folder: Path, rec: dict, policy_class: str = "residual-sac",
                    net_arch=TINY_NET, fill: float = 0.0) -> Path:
    """A checkpoint folder like a learner's: policy.json (a residual-SAC config with
    ``net_arch``), the actor's weights of that shape, the training state (residual_sac.*, not
    part of an artifact), and a pickle-like file the artifact must not take."""
    folder.mkdir(parents=True, exist_ok=True)
    save_file(sac_actor_tensors(net_arch, fill=fill), str(folder / "policy.safetensors"))
    save_file({"policy.w": np.zeros(3, dtype=np.float32)},
              str(folder / "residual_sac.safetensors"))
    (folder / "residual_sac.json").write_text(json.dumps({"format": 2, "identity": {}}))
    (folder / "policy.json").write_text(json.dumps({
        "format": 1, "policy_class": policy_class, "method": rec["cell"]["method"],
        "task": rec["cell"]["task"], "trained_on": rec["cell"]["backend"],
        "seed": rec["cell"]["seed"], "train_episodes": rec["cell"]["train_episodes"],
        "spec_hash": rec["spec_hash"], "task_config": {}, "files": ["policy.safetensors"],
        "config": {"net_arch": list(net_arch), "residual_axes": "position"}}))
    (folder / "replay.pkl").write_bytes(b"\x80\x04N.")
    return folder


def checkpoints(folder: Path, recs: list[dict], **kw) -> dict[int, Path]:
    """A fake checkpoint per record (``folder/seed<s>``), each seed's weights its own values."""
    return {r["cell"]["seed"]: fake_checkpoint(Path(folder) / f"seed{r['cell']['seed']}", r,
                                               fill=0.01 * (r["cell"]["seed"] + 1), **kw)
            for r in recs}


def write_sub(folder: Path, recs: list[dict], name: str = "sub.json", method_name: str = "M",
              policies: dict[int, Path] | None = None, **kw) -> Path:
    """Build and write a submission of ``recs`` into ``folder``; returns its path."""
    sub = build_submission(recs, method_name, policies=policies, **kw)
    return write_submission(sub, folder / name, policies=policies)


def sha256(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def listing(root: Path) -> list[tuple[str, int]]:
    """Every path under ``root`` (relative) with its size (directories -1)."""
    return sorted((p.relative_to(root).as_posix(), p.stat().st_size if p.is_file() else -1)
                  for p in Path(root).rglob("*"))


def replace_artifact_file(sub_path: Path, name: str, content: bytes, seed: int = 0) -> Path:
    """Overwrite seed ``seed``'s artifact file ``name`` (in ``seed-<seed>/`` beside the
    submission at ``sub_path``) with ``content`` and restate its SHA-256 and size in the
    submission (what a cheater can always do)."""
    sub_path = Path(sub_path)
    (sub_path.parent / f"seed-{seed}" / name).write_bytes(content)
    data = json.loads(sub_path.read_text())
    art = next(s for s in data["seeds"] if s["seed"] == seed)["artifact"]
    f = next(f for f in art["files"] if f["name"] == name)
    f["sha256"], f["bytes"] = hashlib.sha256(content).hexdigest(), len(content)
    sub_path.write_text(json.dumps(data))
    return sub_path


def verification(sub_path: Path, rates: Sequence[float], hidden: int = 200,
                 replay_mismatches: int = 0):
    """The verification entry of the submission at ``sub_path`` whose seed i's policy scored
    ``rates[i]`` (in ``seeds`` order) on ``hidden`` hidden episodes and replayed its public
    episodes with ``replay_mismatches`` differences a seed."""
    from resbench.leaderboard.validate import validate_file
    from resbench.leaderboard.verifications import VerificationEntry
    from resbench.leaderboard.verify import entry_of
    sub, problems = validate_file(sub_path)
    assert sub is not None, problems
    counts = {s.seed: (round(r * hidden), hidden) for s, r in zip(sub.seeds, rates)}
    replay = {s.seed: replay_mismatches for s in sub.seeds}
    return VerificationEntry.model_validate(entry_of(sub, sha256(sub_path), counts, replay))


PPO_HIDDEN = [8, 8]
"""``hidden_dims`` of the fake residual-PPO checkpoints (obs 4, act 2: the toy task's)."""
PRIOR_HIDDEN = [6]


def ppo_actor_tensors(hidden=PPO_HIDDEN, obs: int = 4, act: int = 2, fill: float = 0.0,
                      normalization: bool = True) -> dict[str, np.ndarray]:
    """Tensors of rsl_rl's ``MLPModel`` actor as ``resbench.baselines.ppo`` saves it."""
    out, prev = {}, obs
    for i, w in enumerate([*hidden, act]):
        out[f"mlp.{2 * i}.weight"] = np.full((w, prev), fill, dtype=np.float32)
        out[f"mlp.{2 * i}.bias"] = np.full(w, fill, dtype=np.float32)
        prev = w
    out["distribution.std_param"] = np.full(act, 0.1, dtype=np.float32)
    if normalization:
        out.update({"obs_normalizer._mean": np.zeros((1, obs), np.float32),
                    "obs_normalizer._var": np.ones((1, obs), np.float32),
                    "obs_normalizer._std": np.ones((1, obs), np.float32),
                    "obs_normalizer.count": np.array(1, np.int64)})
    return out


def bc_tensors(hidden=PRIOR_HIDDEN, obs: int = 4, act: int = 2,
               fill: float = 0.0) -> dict[str, np.ndarray]:
    """Tensors of ``BcPolicy`` (``resbench.baselines.priors.bc_policy``) as ``save_bc`` saves
    them: the MLP, the normaliser and the bounds."""
    out, prev = {}, obs
    for i, w in enumerate([*hidden, act]):
        out[f"net.{2 * i}.weight"] = np.full((w, prev), fill, dtype=np.float32)
        out[f"net.{2 * i}.bias"] = np.full(w, fill, dtype=np.float32)
        prev = w
    out.update({"obs_mean": np.zeros(obs, np.float32), "obs_std": np.ones(obs, np.float32),
                "action_low": np.full(act, -1.0, np.float32),
                "action_high": np.full(act, 1.0, np.float32),
                "hold_index": np.zeros(act, np.int64), "target_mean": np.zeros(act, np.float32),
                "target_std": np.ones(act, np.float32)})
    return out


def write_bc(folder: Path, tensors: dict[str, np.ndarray], hidden=PRIOR_HIDDEN, obs: int = 4,
             act: int = 2) -> None:
    """``folder/policy.safetensors`` + ``policy.json`` as ``save_bc`` writes them."""
    from safetensors.numpy import save
    folder.mkdir(parents=True, exist_ok=True)
    blob = save(tensors)
    (folder / "policy.safetensors").write_bytes(blob)
    (folder / "policy.json").write_text(json.dumps({
        "format": 1, "policy_class": "bc", "config": {"hidden_sizes": list(hidden)},
        "obs_dim": obs, "act_dim": act, "epoch": 1, "dataset_id": None, "episodes": None,
        "files": ["policy.safetensors"], "tensors_sha256": hashlib.sha256(blob).hexdigest()}))


def fake_ppo_checkpoint(folder: Path, rec: dict, hidden=PPO_HIDDEN, fill: float = 0.0,
                        obs: int = 4, act: int = 2) -> Path:
    """A residual-PPO checkpoint folder as ``save_policy`` writes it (``policy.json`` listing
    ``policy.safetensors`` and ``prior/``, the BC prior in ``prior/``), plus training state and
    a stray file the artifact must not take."""
    from safetensors.numpy import save
    folder.mkdir(parents=True, exist_ok=True)
    write_bc(folder / "prior", bc_tensors(obs=obs, act=act, fill=fill), obs=obs, act=act)
    (folder / "prior" / "notes.pkl").write_bytes(b"\x80\x04N.")       # not taken
    blob = save(ppo_actor_tensors(hidden, obs, act, fill))
    (folder / "policy.safetensors").write_bytes(blob)
    (folder / "resume").mkdir(exist_ok=True)
    (folder / "resume" / "ppo_state.json").write_text("{}")
    (folder / "policy.json").write_text(json.dumps({
        "format": 1, "policy_class": "residual-ppo", "method": rec["cell"]["method"],
        "task": rec["cell"]["task"], "trained_on": rec["cell"]["backend"],
        "seed": rec["cell"]["seed"], "train_episodes": rec["cell"]["train_episodes"],
        "spec_hash": rec["spec_hash"], "task_config": {},
        "config": {"hidden_dims": list(hidden), "residual_scale": [0.1]},
        "obs_dim": obs, "act_dim": act, "residual_scale": [0.1] * act,
        "max_episode_steps": 20, "files": ["policy.safetensors", "prior/"],
        "tensors_sha256": hashlib.sha256(blob).hexdigest()}))
    return folder


def ppo_checkpoints(folder: Path, recs: list[dict], **kw) -> dict[int, Path]:
    """A fake residual-PPO checkpoint per record, each seed's weights its own values."""
    return {r["cell"]["seed"]: fake_ppo_checkpoint(Path(folder) / f"seed{r['cell']['seed']}",
                                                   r, fill=0.01 * (r["cell"]["seed"] + 1), **kw)
            for r in recs}
