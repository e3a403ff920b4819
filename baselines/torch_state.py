"""A torch optimizer's state as safetensors tensors + JSON, and the kill-safe way to write and
read such a checkpoint, for checkpoints that pickle nothing (residual SAC's and residual PPO's)."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import torch
from safetensors.torch import load as load_tensors
from safetensors.torch import save as save_tensors

from resbench.core.atomic import atomic_write


def optimizer_to(prefix: str, opt: torch.optim.Optimizer, tensors: dict) -> dict:
    """Put an optimizer's tensors into ``tensors`` under ``prefix``; return the JSON rest."""
    sd = opt.state_dict()
    state = {}
    for pid, st in sd["state"].items():
        entry = {}
        for name, v in st.items():
            if torch.is_tensor(v):
                tensors[f"{prefix}.{pid}.{name}"] = v.detach().clone().contiguous()
                entry[name] = {"tensor": f"{prefix}.{pid}.{name}"}
            else:
                entry[name] = {"value": v}
        state[str(pid)] = entry
    return {"state": state, "param_groups": sd["param_groups"]}


def optimizer_from(meta: dict, tensors: dict) -> dict:
    """The optimizer state dict that ``optimizer_to`` wrote (``opt.load_state_dict`` takes it)."""
    state = {int(pid): {name: tensors[v["tensor"]] if "tensor" in v else v["value"]
                        for name, v in entry.items()} for pid, entry in meta["state"].items()}
    return {"state": state, "param_groups": meta["param_groups"]}


def write_state(directory: Path, stem: str, tensors: dict, meta: dict, json_name: str,
                also_remove: tuple[str, ...] = ()) -> str:
    """Write a checkpoint that survives a kill at any point: the tensors to a **new** file
    ``<stem>-<first 16 hex digits of their SHA-256>.safetensors``, then ``json_name`` (``meta``
    plus ``tensors_file`` and ``tensors_sha256``) atomically, which commits them; only then are
    the other ``<stem>-*.safetensors`` files (and ``also_remove``) deleted. Until the JSON is
    replaced, the previous JSON still names its own, whole, tensor file. Returns the file name."""
    blob = save_tensors(tensors)
    digest = hashlib.sha256(blob).hexdigest()
    name = f"{stem}-{digest[:16]}.safetensors"
    with atomic_write(directory / name, "wb") as f:
        f.write(blob)
    with atomic_write(directory / json_name) as f:
        json.dump({**meta, "tensors_file": name, "tensors_sha256": digest}, f)
    for old in [*directory.glob(f"{stem}-*.safetensors"), *(directory / n for n in also_remove)]:
        if old.name != name:
            old.unlink(missing_ok=True)
    return name


def tensors_path(directory: Path, meta: dict, default_file: str | None = None) -> Path:
    """The tensor file that the checkpoint JSON ``meta`` commits (``default_file``: the fixed
    name used before checkpoints named their tensor file)."""
    return Path(directory) / meta.get("tensors_file", default_file)


def read_state(directory: Path, meta: dict, json_name: str, restart: str,
               default_file: str | None = None) -> dict:
    """The tensors that ``meta`` (read from ``json_name``) commits, checked against its SHA-256;
    ``ValueError`` ending with ``restart`` (what to delete) if the file is unreadable or
    damaged. ``default_file``: the name before checkpoints named their tensor file."""
    tpath = tensors_path(directory, meta, default_file)
    try:
        blob = tpath.read_bytes()
    except OSError as e:
        raise ValueError(f"{tpath}, named by {json_name}, is unreadable ({e}); {restart}") \
            from None
    if hashlib.sha256(blob).hexdigest() != meta["tensors_sha256"]:
        raise ValueError(f"{tpath} does not match {json_name} (damaged?); {restart}")
    return load_tensors(blob)


def state_digest(state: dict) -> str:
    """SHA-256 (16 hex digits) of a module's ``state_dict``: every entry's name, dtype, shape
    and bytes, in name order. Two modules with the same digest hold the same numbers — how a
    record shows that two arms started from the same prior or the same initial residual."""
    h = hashlib.sha256()
    for name in sorted(state):
        t = state[name].detach().cpu().contiguous()
        h.update(json.dumps([name, str(t.dtype), list(t.shape)]).encode())
        h.update(t.numpy().tobytes() if t.dtype != torch.bfloat16 else
                 t.view(torch.int16).numpy().tobytes())
    return h.hexdigest()[:16]
