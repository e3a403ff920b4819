"""The weights define the network: a policy artifact's architecture, read from its safetensors
header alone, must be the one its ``policy.json`` describes, within the schema's caps, before
anything is loaded or allocated.

A policy loader (``POLICY_LOADERS``) builds the network ``policy.json`` describes and then copies
the weights in. ``policy.json`` is submitted data: ``net_arch [200000, 200000]`` beside a 300 kB
weight file makes the loader allocate ≈ 160 GB first. So ``validate`` and ``verify``:

1. parse the safetensors header by hand (``read_header``): the 8-byte little-endian header
   length, the JSON header read as hostile JSON (``validate.parse_json_text``), each tensor's
   dtype, shape and byte range; the ranges must tile the data exactly (``data_offsets`` in order,
   no gap, no overlap, ending at the file's end — the format's own rule), so a header cannot
   claim tensors the file does not hold. Only ``8 + header length`` bytes are read; no tensor.
2. count the parameters (plain integers, nothing allocated) and refuse more than
   ``schema.MAX_POLICY_PARAMETERS``; the file's size is capped by ``schema.MAX_WEIGHTS_BYTES``
   (the schema refuses a larger ``bytes`` before any file is opened).
3. derive from ``policy.json`` (parsed with the policy class's own config, as its loader does)
   the exact name → shape map of the tensors its loader would build (``RULES``), refusing a
   described network over the cap, and compare: any missing, extra or differently shaped tensor
   is refused with a one-line reason. Fields of ``policy.json`` that size other allocations of
   the loader (replay buffer, critics, demonstrations) are bounded too.

A ``residual-ppo`` policy is two networks: the residual actor (``policy.json`` +
``policy.safetensors``: rsl_rl's ``MLPModel`` of ``config.hidden_dims`` from ``obs_dim`` to
``act_dim``) and its BC prior in the artifact's one sub-folder (``prior/policy.json`` +
``prior/policy.safetensors``, checked by the ``bc`` rule). Both are checked, the parameter cap
counts both, and the two must compose (the same ``obs_dim`` and ``act_dim``; one
``residual_scale`` per action; each ``policy.json``'s ``tensors_sha256`` is its weight file's, as
the loaders require).
"""

from __future__ import annotations

import math
import os
import stat
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from resbench.leaderboard.problems import safe_text
from resbench.leaderboard.schema import MAX_POLICY_PARAMETERS, MAX_WEIGHTS_BYTES

MAX_HEADER_BYTES = 100_000
"""Longest safetensors header read (a real policy's is ≈ 600 bytes: 8 tensors)."""
MAX_TENSORS = 256
MAX_DIMS = 8
DTYPE_BYTES = {"BOOL": 1, "U8": 1, "I8": 1, "F8_E4M3": 1, "F8_E5M2": 1, "I16": 2, "U16": 2,
               "F16": 2, "BF16": 2, "I32": 4, "U32": 4, "F32": 4, "I64": 8, "U64": 8, "F64": 8}
"""safetensors' dtypes and their sizes in bytes."""


class ArchitectureError(ValueError):
    """A weight file or ``policy.json`` that does not define an acceptable network; the message
    is one line saying what differs."""


@dataclass(frozen=True)
class TensorInfo:
    """One tensor as the header states it."""

    dtype: str
    shape: tuple[int, ...]


def _fmt(n: int) -> str:
    return f"{n:,}"


def read_header(path: Path | str) -> dict[str, TensorInfo]:
    """The tensors of the safetensors file at ``path`` (module docstring, step 1), read without
    loading any tensor; ``ArchitectureError`` for anything malformed or over the caps."""
    from resbench.leaderboard.validate import parse_json_text
    path = Path(path)
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0))
    except OSError as e:
        raise ArchitectureError(f"{path.name}: cannot open ({e.strerror})") from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise ArchitectureError(f"{path.name}: not a regular file")
        size = st.st_size
        if size > MAX_WEIGHTS_BYTES:
            raise ArchitectureError(f"{path.name}: {_fmt(size)} bytes; weight files are at most "
                                    f"{_fmt(MAX_WEIGHTS_BYTES)}")
        head = os.read(fd, 8)
        if len(head) < 8:
            raise ArchitectureError(f"{path.name}: not a safetensors file (shorter than its "
                                    f"8-byte header length)")
        (n,) = struct.unpack("<Q", head)
        if n > MAX_HEADER_BYTES or 8 + n > size:
            raise ArchitectureError(f"{path.name}: not a safetensors file (header length "
                                    f"{_fmt(n)}: at most {_fmt(MAX_HEADER_BYTES)} and within the "
                                    f"file's {_fmt(size)} bytes)")
        raw = b""
        while len(raw) < n:
            chunk = os.read(fd, n - len(raw))
            if not chunk:
                break
            raw += chunk
    finally:
        os.close(fd)
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise ArchitectureError(f"{path.name}: its safetensors header is not UTF-8") from None
    obj, problems = parse_json_text(text, max_depth=4)
    if problems or not isinstance(obj, dict):
        why = problems[0][1] if problems else "not a JSON object"
        raise ArchitectureError(f"{path.name}: bad safetensors header ({why})")
    return _tensors(path.name, obj, size - 8 - n)


def _tensors(name: str, header: dict, body: int) -> dict[str, TensorInfo]:
    meta = header.get("__metadata__", {})
    if not isinstance(meta, dict) or not all(isinstance(v, str) for v in meta.values()):
        raise ArchitectureError(f"{name}: __metadata__ must map names to strings")
    entries = {k: v for k, v in header.items() if k != "__metadata__"}
    if not entries:
        raise ArchitectureError(f"{name}: a safetensors file without tensors")
    if len(entries) > MAX_TENSORS:
        raise ArchitectureError(f"{name}: {len(entries)} tensors; at most {MAX_TENSORS}")
    out: dict[str, TensorInfo] = {}
    ranges = []
    for key, e in entries.items():
        where = f"{name}: tensor {safe_text(key, 60)!r}"
        if not isinstance(e, dict) or set(e) != {"dtype", "shape", "data_offsets"}:
            raise ArchitectureError(f"{where}: needs exactly dtype, shape and data_offsets")
        dtype, shape, offsets = e["dtype"], e["shape"], e["data_offsets"]
        if dtype not in DTYPE_BYTES:
            raise ArchitectureError(f"{where}: unknown dtype {safe_text(repr(dtype), 20)}")
        if not isinstance(shape, list) or len(shape) > MAX_DIMS or not all(
                isinstance(d, int) and not isinstance(d, bool) and 0 <= d < 2 ** 40
                for d in shape):
            raise ArchitectureError(f"{where}: shape must be at most {MAX_DIMS} sizes in "
                                    f"[0, 2**40)")
        if not (isinstance(offsets, list) and len(offsets) == 2 and all(
                isinstance(o, int) and not isinstance(o, bool) and o >= 0 for o in offsets)):
            raise ArchitectureError(f"{where}: data_offsets must be [begin, end]")
        nbytes = math.prod(shape) * DTYPE_BYTES[dtype]
        if offsets[1] - offsets[0] != nbytes:
            raise ArchitectureError(f"{where}: shape {shape} of {dtype} needs {_fmt(nbytes)} "
                                    f"bytes, data_offsets give {_fmt(offsets[1] - offsets[0])}")
        ranges.append((offsets[0], offsets[1], key))
        out[key] = TensorInfo(dtype, tuple(shape))
    at = 0
    for begin, end, key in sorted(ranges):
        if begin != at:
            raise ArchitectureError(f"{name}: tensor data is not contiguous at "
                                    f"{safe_text(key, 60)!r} (offset {_fmt(begin)}, expected "
                                    f"{_fmt(at)})")
        at = end
    if at != body:
        raise ArchitectureError(f"{name}: the header's tensors need {_fmt(at)} bytes of data, "
                                f"the file holds {_fmt(body)}")
    return out


def parameter_count(shapes) -> int:
    """Elements of all tensors (``{name: TensorInfo or shape}``), as a plain integer."""
    return sum(math.prod(s.shape if isinstance(s, TensorInfo) else s) for s in shapes.values())


# ---------------------------------------------------------------------------- per policy class
@dataclass(frozen=True)
class Rule:
    """How one policy class's ``policy.json`` determines its tensors."""

    shapes: Callable[[dict], dict[str, tuple[int, ...]]]
    """``policy.json`` → the exact ``{tensor name: shape}`` its loader builds and fills;
    ``ArchitectureError`` for a ``policy.json`` it cannot accept."""
    describe: Callable[[dict], str]
    """``policy.json`` → the fields that define the network, for messages."""


def _bounded(value, limit: int, what: str) -> None:
    if isinstance(value, int) and value > limit:
        raise ArchitectureError(f"policy.json's {what} {_fmt(value)}: at most {_fmt(limit)} "
                                f"(the loader allocates by it)")


def _mlp(prefix: str, sizes: list[int], step: int = 2) -> dict[str, tuple[int, ...]]:
    """``Sequential`` of Linear layers (``step`` modules apart: Linear, activation) from
    ``sizes[0]`` through ``sizes[-1]``."""
    out = {}
    for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:])):
        out[f"{prefix}{step * i}.weight"] = (b, a)
        out[f"{prefix}{step * i}.bias"] = (b,)
    return out


def _config(cls, overrides, where: str):
    from resbench.core.config import ConfigError, apply_overrides
    try:
        return apply_overrides(cls(), overrides, where)
    except (ConfigError, ValueError, TypeError) as e:
        raise ArchitectureError(f"{where}: {safe_text(' '.join(str(e).split()), 200)}") from None


SAC_BOUNDS = {"buffer_size": 1_000_000, "n_critics": 10, "batch_size": 100_000}
"""Bounds of ``residual-sac`` config fields by which the loader allocates (the suite's policies:
100 000, 2, 256)."""
DEMO_BOUND = 1_000
"""Most demonstrations / ProMP basis functions a loader refits from (the suite's: 20 / 20)."""


def _sac_config(meta: dict):
    from resbench.baselines.sac.config import SacConfig
    config = meta.get("config")
    if not isinstance(config, dict):
        raise ArchitectureError("policy.json has no config (a residual-sac policy needs one)")
    # as the loader reads it (resbench.baselines.sac.checkpoint.load_policy)
    config = {"test_policy": "mean", "test_actor": "last", "residual_axes": "pose", **config}
    for k, limit in SAC_BOUNDS.items():
        _bounded(config.get(k), limit, k)
    demos, promp = config.get("demos"), config.get("promp")
    _bounded(demos.get("n") if isinstance(demos, dict) else None, DEMO_BOUND, "demos.n")
    _bounded(promp.get("n_basis") if isinstance(promp, dict) else None, DEMO_BOUND,
             "promp.n_basis")
    _bound_widths(config.get("net_arch"), "net_arch")
    return _config(SacConfig, config, "policy.json config")


def _bound_widths(widths, what: str) -> None:
    """Refuse a described network over the cap from its widths alone (before any dataclass)."""
    if isinstance(widths, list) and all(isinstance(w, int) for w in widths):
        if len(widths) > 64:
            raise ArchitectureError(f"policy.json's {what} has {len(widths)} layers; at most 64")
        params = sum(a * b for a, b in zip(widths[:-1], widths[1:])) + sum(widths)
        if params > MAX_POLICY_PARAMETERS or any(w > MAX_POLICY_PARAMETERS for w in widths):
            raise ArchitectureError(f"policy.json's {what} {widths} describes a network of at "
                                    f"least {_fmt(max(params, max(widths, default=0)))} "
                                    f"parameters; at most {_fmt(MAX_POLICY_PARAMETERS)} are "
                                    f"accepted")


def _sac_shapes(meta: dict) -> dict[str, tuple[int, ...]]:
    """SB3's SAC actor (``resbench.baselines.sac.algorithm.build_model``): ``latent_pi`` (Linear,
    ReLU per ``net_arch`` width) from the residual's features, then ``mu`` and ``log_std`` to the
    learner's action (``residual_axes``)."""
    from resbench.baselines.residual.promp_composition import FEATURE_DIM
    c = _sac_config(meta)
    obs = FEATURE_DIM if c.last_action_feature else FEATURE_DIM - 6
    act = len(c.axes)
    widths = list(c.net_arch)
    out = _mlp("latent_pi.", [obs, *widths])
    out.update({"mu.weight": (act, widths[-1]), "mu.bias": (act,),
                "log_std.weight": (act, widths[-1]), "log_std.bias": (act,)})
    return out


def _bc_shapes(meta: dict) -> dict[str, tuple[int, ...]]:
    """``resbench.baselines.priors.bc_policy.BcPolicy``: ``net`` (Linear, activation per hidden
    width) from ``obs_dim`` to ``act_dim``, and its normaliser / bound buffers."""
    obs, act = meta.get("obs_dim"), meta.get("act_dim")
    for name, v in (("obs_dim", obs), ("act_dim", act)):
        if isinstance(v, bool) or not isinstance(v, int) or not 1 <= v <= 100_000:
            raise ArchitectureError(f"policy.json's {name} must be an integer in [1, 100000], got "
                                    f"{safe_text(repr(v), 30)}")
    cfg = meta.get("config")
    if not isinstance(cfg, dict):
        raise ArchitectureError("policy.json has no config (a bc policy needs one)")
    hidden = cfg.get("hidden_sizes")
    _bound_widths([obs, *hidden, act] if isinstance(hidden, list) else None, "hidden_sizes")
    from resbench.baselines.priors.bc_policy import BcConfig
    c = _config(BcConfig, cfg, "policy.json config")
    out = _mlp("net.", [obs, *c.hidden_sizes, act])
    out.update({"obs_mean": (obs,), "obs_std": (obs,), "action_low": (act,),
                "action_high": (act,), "hold_index": (act,), "target_mean": (act,),
                "target_std": (act,)})
    return out


def _dim(meta: dict, name: str) -> int:
    v = meta.get(name)
    if isinstance(v, bool) or not isinstance(v, int) or not 1 <= v <= 100_000:
        raise ArchitectureError(f"policy.json's {name} must be an integer in [1, 100000], got "
                                f"{safe_text(repr(v), 30)}")
    return v


def _ppo_shapes(meta: dict) -> dict[str, tuple[int, ...]]:
    """The residual actor of ``resbench.baselines.ppo.checkpoint.load_policy``: rsl_rl's
    ``MLPModel`` (``mlp``: Linear, activation per ``config.hidden_dims`` width, from ``obs_dim``
    to ``act_dim``), its scalar Gaussian std and, with ``obs_normalization``, its empirical
    normaliser."""
    obs, act = _dim(meta, "obs_dim"), _dim(meta, "act_dim")
    cfg = meta.get("config")
    if not isinstance(cfg, dict):
        raise ArchitectureError("policy.json has no config (a residual-ppo policy needs one)")
    hidden = cfg.get("hidden_dims")
    _bound_widths([obs, *hidden, act] if isinstance(hidden, list) else None, "hidden_dims")
    scale = meta.get("residual_scale")
    if not isinstance(scale, list) or len(scale) != act:
        raise ArchitectureError(f"policy.json's residual_scale must list one number per action "
                                f"(act_dim {act})")
    from resbench.baselines.ppo.config import ResidualPpoConfig
    c = _config(ResidualPpoConfig, cfg, "policy.json config")
    out = _mlp("mlp.", [obs, *c.hidden_dims, act])
    out["distribution.std_param"] = (act,)
    if c.obs_normalization:
        out.update({"obs_normalizer._mean": (1, obs), "obs_normalizer._var": (1, obs),
                    "obs_normalizer._std": (1, obs), "obs_normalizer.count": ()})
    return out


RULES: dict[str, Rule] = {
    "residual-sac": Rule(_sac_shapes, lambda m: "net_arch "
                         f"{safe_text(repr((m.get('config') or {}).get('net_arch')), 60)}"),
    "bc": Rule(_bc_shapes, lambda m: f"obs_dim {safe_text(repr(m.get('obs_dim')), 20)}, "
               "hidden_sizes "
               f"{safe_text(repr((m.get('config') or {}).get('hidden_sizes')), 60)}, "
               f"act_dim {safe_text(repr(m.get('act_dim')), 20)}"),
    "residual-ppo": Rule(_ppo_shapes, lambda m: f"obs_dim {safe_text(repr(m.get('obs_dim')), 20)}"
                         ", hidden_dims "
                         f"{safe_text(repr((m.get('config') or {}).get('hidden_dims')), 60)}, "
                         f"act_dim {safe_text(repr(m.get('act_dim')), 20)}"),
}
"""Policy class → how its ``policy.json`` determines its tensors (a test keeps every class of
``POLICY_LOADERS`` here and checks each rule against the real network's ``state_dict``)."""


PRIOR_CLASS = "bc"
"""The class of a residual-PPO policy's prior (``prior/policy.json``)."""


@dataclass(frozen=True)
class _Part:
    """One network of a policy: its class, ``policy.json`` and weights, and how messages name
    them."""

    policy_class: str
    meta: dict
    tensors: dict[str, TensorInfo]
    weights: str = "the weights"
    sidecar: str = "policy.json"


def _shapes_of(part: _Part) -> dict[str, tuple[int, ...]]:
    try:
        return RULES[part.policy_class].shapes(part.meta)
    except ArchitectureError as e:
        if part.sidecar == "policy.json":
            raise
        msg = str(e)
        raise ArchitectureError(msg.replace("policy.json", part.sidecar, 1)
                                if "policy.json" in msg else f"{part.sidecar}: {msg}") from None


def check_architecture(policy_class: str, meta: dict, tensors: dict[str, TensorInfo],
                       prior: tuple[dict, dict[str, TensorInfo]] | None = None,
                       digests: dict[str, str] | None = None) -> None:
    """Refuse (``ArchitectureError``, one line) weights over the cap or not of the network
    ``meta`` (``policy.json``) describes (module docstring, steps 2–3). A ``residual-ppo``
    policy needs ``prior``: its BC prior's ``(prior/policy.json, prior/policy.safetensors
    header)``, checked as a ``bc`` policy, the cap counting both networks; ``digests`` (artifact
    file name → SHA-256), where given, must match each ``policy.json``'s ``tensors_sha256``."""
    from resbench.leaderboard.schema import PRIOR_CLASSES
    rule = RULES.get(policy_class)
    if rule is None:
        raise ArchitectureError(f"no architecture rule for policy class {policy_class!r}")
    parts = [_Part(policy_class, meta, tensors)]
    if policy_class in PRIOR_CLASSES:
        if prior is None:
            raise ArchitectureError(f"a {policy_class} policy needs its BC prior "
                                    f"(prior/policy.json and prior/policy.safetensors)")
        pmeta, ptensors = prior
        if pmeta.get("policy_class") != PRIOR_CLASS:
            raise ArchitectureError(f"prior/policy.json names policy class "
                                    f"{safe_text(repr(pmeta.get('policy_class')), 40)}; a "
                                    f"{policy_class} policy's prior is a {PRIOR_CLASS!r} policy")
        parts.append(_Part(PRIOR_CLASS, pmeta, ptensors, "the prior's weights",
                           "prior/policy.json"))
    elif prior is not None:
        raise ArchitectureError(f"a {policy_class} policy has no prior/ folder")
    params = sum(parameter_count(p.tensors) for p in parts)
    if params > MAX_POLICY_PARAMETERS:
        both = " (policy and prior)" if len(parts) > 1 else ""
        raise ArchitectureError(f"the weights{both} hold {_fmt(params)} parameters; at most "
                                f"{_fmt(MAX_POLICY_PARAMETERS)} are accepted")
    wants = [_shapes_of(p) for p in parts]
    described = sum(parameter_count(w) for w in wants)
    if described > MAX_POLICY_PARAMETERS:
        what = "; ".join(f"{p.sidecar} ({RULES[p.policy_class].describe(p.meta)})"
                         for p in parts)
        raise ArchitectureError(f"{what} describe{'s' * (len(parts) == 1)} a network of "
                                f"{_fmt(described)} parameters; at most "
                                f"{_fmt(MAX_POLICY_PARAMETERS)} are accepted")
    for part, want in zip(parts, wants):
        _compare(part, want)
    if len(parts) > 1:
        for name in ("obs_dim", "act_dim"):
            if meta.get(name) != parts[1].meta.get(name):
                raise ArchitectureError(f"policy.json's {name} "
                                        f"{safe_text(repr(meta.get(name)), 20)} differs from "
                                        f"its prior's "
                                        f"{safe_text(repr(parts[1].meta.get(name)), 20)}: the "
                                        f"residual and the prior act on one observation and "
                                        f"one action")
    if digests is not None and policy_class in PRIOR_CLASSES:
        for part, weights in zip(parts, ("policy.safetensors", "prior/policy.safetensors")):
            if part.meta.get("tensors_sha256") != digests.get(weights):
                raise ArchitectureError(f"{part.sidecar}'s tensors_sha256 is not the SHA-256 of "
                                        f"{weights} (its loader refuses it)")


def _compare(part: _Part, want: dict[str, tuple[int, ...]]) -> None:
    """Refuse ``part``'s tensors unless they are exactly ``want``'s names and shapes."""
    rule, meta, tensors = RULES[part.policy_class], part.meta, part.tensors
    missing = sorted(set(want) - set(tensors))
    extra = sorted(set(tensors) - set(want))
    if missing or extra:
        parts = []
        if missing:
            parts.append(f"lack {', '.join(safe_text(k, 40) for k in missing[:3])}")
        if extra:
            parts.append(f"hold unknown {', '.join(safe_text(k, 40) for k in extra[:3])}")
        raise ArchitectureError(f"{part.weights} {' and '.join(parts)}: they are not the "
                                f"network {part.sidecar} describes ({rule.describe(meta)})")
    for k in sorted(want):
        if tensors[k].shape != want[k]:
            raise ArchitectureError(f"{part.weights}' {safe_text(k, 40)} has shape "
                                    f"{list(tensors[k].shape)}, the network {part.sidecar} "
                                    f"describes ({rule.describe(meta)}) needs {list(want[k])}")
