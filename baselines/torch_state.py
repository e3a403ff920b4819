"""A torch optimizer's state as safetensors tensors + JSON, for checkpoints that pickle nothing
(residual SAC's and residual PPO's)."""

from __future__ import annotations

import torch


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
