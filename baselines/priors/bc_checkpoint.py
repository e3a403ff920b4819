"""Behaviour-cloning checkpoints: a ``BcPolicy`` saved as safetensors + JSON, and loaded back.

``save_bc`` writes ``directory/policy.safetensors`` (the network's weights and the normalizer /
clip buffers) and then ``policy.json`` (config, dims, epoch, dataset id, train/validation
episode ids, SHA-256 of the tensor file), both atomically, the JSON last, so a directory with a
readable JSON holds a complete checkpoint. ``load_bc`` reads only these two files: nothing is
unpickled.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

from safetensors.torch import load as load_tensors
from safetensors.torch import save as save_tensors

from resbench.baselines.priors.bc_policy import BcConfig, BcPolicy
from resbench.core.atomic import atomic_write
from resbench.core.config import ConfigError, apply_overrides, to_dict

POLICY_CLASS = "bc"
"""``policy_class`` in a BC checkpoint's ``policy.json``."""
POLICY_TENSORS = "policy.safetensors"
POLICY_JSON = "policy.json"
_FORMAT = 1


def save_bc(directory: Path | str, policy: BcPolicy, epoch: int, dataset_id: str | None = None,
            episodes: dict | None = None) -> Path:
    """Write ``policy.safetensors`` then ``policy.json`` to ``directory`` (atomically, JSON last);
    returns ``directory``."""
    directory = Path(directory)
    tensors = {k: v.detach().clone().contiguous() for k, v in policy.state_dict().items()}
    blob = save_tensors(tensors)
    with atomic_write(directory / POLICY_TENSORS, "wb") as f:
        f.write(blob)
    meta = {"format": _FORMAT, "policy_class": POLICY_CLASS, "config": to_dict(policy.config),
            "obs_dim": policy.obs_dim, "act_dim": policy.act_dim, "epoch": int(epoch),
            "dataset_id": dataset_id, "episodes": episodes, "files": [POLICY_TENSORS],
            "tensors_sha256": hashlib.sha256(blob).hexdigest()}
    with atomic_write(directory / POLICY_JSON) as f:
        json.dump(meta, f, indent=1, sort_keys=True)
        f.write("\n")
    return directory


def bc_checkpoint_info(directory: Path | str) -> dict:
    """The validated ``policy.json`` of a BC checkpoint (config, dims, epoch, dataset id,
    episodes); ``ValueError`` naming the file if it is missing or not a BC checkpoint."""
    jpath = Path(directory) / POLICY_JSON
    try:
        meta = json.loads(jpath.read_text())
    except FileNotFoundError:
        raise ValueError(f"{jpath}: missing — {directory} is not a BC checkpoint (pass an "
                         f"epoch_<k> directory that train_bc wrote)") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise ValueError(f"{jpath}: unreadable ({e})") from None
    if not isinstance(meta, dict) or meta.get("policy_class") != POLICY_CLASS:
        raise ValueError(f"{jpath}: not a BC policy (policy_class "
                         f"{meta.get('policy_class') if isinstance(meta, dict) else None!r})")
    if meta.get("format") != _FORMAT:
        raise ValueError(f"{jpath}: format {meta.get('format')!r}, expected {_FORMAT}")
    for key in ("config", "obs_dim", "act_dim", "epoch", "tensors_sha256"):
        if key not in meta:
            raise ValueError(f"{jpath}: lacks {key!r}")
    return meta


def load_bc(directory: Path | str) -> BcPolicy:
    """The ``BcPolicy`` saved in ``directory`` (eval mode). Reads only ``policy.json`` and
    ``policy.safetensors``; ``ValueError`` if either is missing, damaged or inconsistent."""
    directory = Path(directory)
    meta = bc_checkpoint_info(directory)
    tpath = directory / POLICY_TENSORS
    try:
        blob = tpath.read_bytes()
    except FileNotFoundError:
        raise ValueError(f"{tpath}: missing, though {POLICY_JSON} names it") from None
    if hashlib.sha256(blob).hexdigest() != meta["tensors_sha256"]:
        raise ValueError(f"{tpath} does not match {POLICY_JSON} (edited or from another "
                         f"checkpoint)")
    try:
        cfg = apply_overrides(BcConfig(), meta["config"], f"{directory / POLICY_JSON} config")
    except ConfigError as e:
        raise ValueError(str(e)) from None
    try:
        tensors = load_tensors(blob)
    except Exception as e:  # safetensors raises its own error types
        raise ValueError(f"{tpath}: unreadable safetensors ({type(e).__name__}: {e})") from None
    policy = BcPolicy(meta["obs_dim"], meta["act_dim"], cfg)
    try:
        policy.load_state_dict(tensors, strict=True)
    except RuntimeError as e:
        raise ValueError(f"{tpath}: the tensors do not fit the network of {POLICY_JSON} "
                         f"({e})") from None
    return policy.eval()
