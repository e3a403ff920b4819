"""The weights define the network: safetensors headers read by hand, each policy class's rule
checked against the real network, and oversized or mismatched policies refused with exit 2 and
one line, before anything is allocated."""

from __future__ import annotations

import json
import os
import re
import struct
import subprocess
import sys
import tracemalloc
from pathlib import Path

import numpy as np
import pytest
from safetensors import safe_open
from safetensors.numpy import save_file

import leaderboard_helpers as lh
from resbench.leaderboard import architecture as arch
from resbench.leaderboard.architecture import ArchitectureError, check_architecture, read_header
from resbench.leaderboard.schema import MAX_POLICY_PARAMETERS, MAX_WEIGHTS_BYTES
from resbench.leaderboard.validate import validate_file

REAL = Path(__file__).resolve().parent / "data" / "residual-sac-seed0"
"""A real policy: seed 0 of a residual-variance-gate run on block insertion (PyBullet, 50
training episodes; formerly on the committed board)."""
WIDE = [200_000, 200_000]
PPO_REAL = Path(__file__).resolve().parent / "data" / "residual-ppo-write-on-paper"
"""The ``policy.json`` files (policy and prior) of a real residual-PPO policy at its default
architecture: seed 0 of ``benchmark run write-on-paper residual-ppo --train-episodes 12 --set
method.workers=0`` (PyBullet): obs 62, act 22, hidden_dims [256, 256, 128], prior hidden_sizes
[256, 256]. Its weight files (472,472 and 352,272 bytes) are not committed: the weights must be
exactly the networks these describe, so the described count is theirs."""


@pytest.fixture
def submission(tmp_path, learner_records, checkpoint):
    """A valid submission with a residual-SAC artifact of net_arch [8, 8]."""
    return lh.write_sub(tmp_path / "sub", learner_records, policies=checkpoint)


def _policy_json(sub: Path) -> dict:
    return json.loads((sub.parent / "seed-0" / "policy.json").read_text())


def _with_policy_json(sub: Path, **config) -> Path:
    meta = _policy_json(sub)
    meta["config"].update(config)
    return lh.replace_artifact_file(sub, "policy.json", json.dumps(meta).encode())


def _header_bytes(header: dict, body: bytes = b"") -> bytes:
    h = json.dumps(header).encode()
    return struct.pack("<Q", len(h)) + h + body


# ------------------------------------------------------------------------------- the header
def test_header_matches_safetensors_own_reading(tmp_path):
    files = sorted(REAL.glob("*.safetensors"))
    p = tmp_path / "t.safetensors"
    save_file({"a": np.zeros((3, 4), np.float32), "b": np.zeros(5, np.int64),
               "c": np.zeros((2, 0, 7), np.float16)}, str(p), metadata={"k": "v"})
    for f in [p, *files]:
        mine = read_header(f)
        with safe_open(str(f), framework="np") as g:
            theirs = {k: tuple(g.get_slice(k).get_shape()) for k in g.keys()}
        assert {k: v.shape for k, v in mine.items()} == theirs, f
    assert read_header(p)["b"].dtype == "I64"


@pytest.mark.parametrize("raw, words", [
    (b"", "shorter than its 8-byte"),
    (b"\xff" * 8 + b"{}", "header length"),
    (struct.pack("<Q", 100) + b"{}", "header length"),
    (_header_bytes({}), "without tensors"),
    (_header_bytes([1]), "not a JSON object"),
    (_header_bytes({"w": {"dtype": "F32", "shape": [2], "data_offsets": [0, 8]}}),
     "need 8 bytes of data, the file holds 0"),
    (_header_bytes({"w": {"dtype": "F32", "shape": [2], "data_offsets": [0, 4]}}, b"\0" * 4),
     "needs 8 bytes"),
    (_header_bytes({"w": {"dtype": "F32", "shape": WIDE, "data_offsets": [0, 8]}}, b"\0" * 8),
     "needs 160,000,000,000 bytes"),
    (_header_bytes({"w": {"dtype": "F32", "shape": WIDE,
                          "data_offsets": [0, 4 * 200_000 ** 2]}}, b"\0" * 8),
     "the file holds 8"),
    (_header_bytes({"a": {"dtype": "F32", "shape": [1], "data_offsets": [4, 8]},
                    "b": {"dtype": "F32", "shape": [1], "data_offsets": [4, 8]}}, b"\0" * 8),
     "not contiguous"),
    (_header_bytes({"w": {"dtype": "PICKLE", "shape": [1], "data_offsets": [0, 1]}}, b"\0"),
     "unknown dtype"),
    (_header_bytes({"w": {"dtype": "F32", "shape": [-1], "data_offsets": [0, 0]}}), "shape"),
    (_header_bytes({"w": {"dtype": "F32", "shape": [1], "data_offsets": [0, 4], "x": 1}},
                   b"\0" * 4), "exactly dtype, shape and data_offsets"),
    (struct.pack("<Q", 9) + b'{"a": NaN}', "NaN"),
    (struct.pack("<Q", 2) + b"\xff\xfe", "not UTF-8"),
])
def test_malformed_headers_are_refused(tmp_path, raw, words):
    p = tmp_path / "w.safetensors"
    p.write_bytes(raw)
    with pytest.raises(ArchitectureError, match=words.replace("(", r"\(")) as e:
        read_header(p)
    assert "\n" not in str(e.value)


def test_oversized_file_is_refused_from_its_size(tmp_path):
    p = tmp_path / "w.safetensors"
    with open(p, "wb") as f:                              # sparse: no disk, no memory
        f.truncate(MAX_WEIGHTS_BYTES + 1)
    with pytest.raises(ArchitectureError, match="weight files are at most"):
        read_header(p)


# ------------------------------------------------------------------------ rules vs networks
def test_every_policy_class_has_a_rule():
    from resbench.baselines.methods import POLICY_LOADERS
    assert set(arch.RULES) == set(POLICY_LOADERS)


@pytest.mark.parametrize("config", [{"net_arch": [8, 8]},
                                    {"net_arch": [16, 4, 5], "residual_axes": "pose"},
                                    {"net_arch": [6], "last_action_feature": False,
                                     "residual_axes": "lateral"}])
def test_sac_rule_is_the_real_actor(config):
    """The loader's model (``build_model`` of the config as the loader parses it)."""
    from resbench.baselines.sac.algorithm import build_model
    meta = {"config": config}
    model = build_model(arch._sac_config(meta), 0)
    real = {k: tuple(v.shape) for k, v in model.actor.state_dict().items()}
    assert arch.RULES["residual-sac"].shapes(meta) == real


def test_sac_rule_reads_an_old_policy_as_its_loader_does():
    """A policy.json without residual_axes is a pose (6-action) policy (the committed one)."""
    meta = json.loads((REAL / "policy.json").read_text())
    check_architecture("residual-sac", meta, read_header(REAL / "policy.safetensors"))
    assert arch.RULES["residual-sac"].shapes(meta)["mu.weight"] == (6, 256)


@pytest.mark.parametrize("hidden", [(8, 4), (5,)])
def test_bc_rule_is_the_real_network(hidden):
    from resbench.baselines.priors.bc_policy import BcConfig, BcPolicy
    policy = BcPolicy(11, 3, BcConfig(hidden_sizes=hidden))
    real = {k: tuple(v.shape) for k, v in policy.state_dict().items()}
    meta = {"obs_dim": 11, "act_dim": 3, "config": {"hidden_sizes": list(hidden)}}
    assert arch.RULES["bc"].shapes(meta) == real


def test_caps_hold_the_suite_s_policies_with_room():
    """The real residual-SAC policy: 77,580 parameters, 310,952 bytes; the caps are
    ≈ 50× and ≈ 100× that."""
    f = REAL / "policy.safetensors"
    n = arch.parameter_count(read_header(f))
    assert n == 77_580 and MAX_POLICY_PARAMETERS >= 50 * n
    assert f.stat().st_size == 310_952 and MAX_WEIGHTS_BYTES >= 100 * f.stat().st_size


@pytest.mark.parametrize("config", [{"hidden_dims": [8, 4]},
                                    {"hidden_dims": [5], "obs_normalization": False,
                                     "activation": "tanh"}])
def test_ppo_rule_is_the_real_actor(config):
    """The loader's actor (``resbench.baselines.ppo.checkpoint.load_policy``: rsl_rl's
    ``MLPModel`` of the config as the loader parses it)."""
    import torch
    from rsl_rl.models import MLPModel
    from tensordict import TensorDict
    from resbench.baselines.ppo.config import ResidualPpoConfig
    from resbench.baselines.ppo.runner import actor_cfg
    from resbench.core.config import apply_overrides
    cfg = apply_overrides(ResidualPpoConfig(), config, "test")
    obs = TensorDict({"policy": torch.zeros(1, 9)}, batch_size=[1])
    actor = MLPModel(obs, {"actor": ["policy"]}, "actor", 3,
                     **{k: v for k, v in actor_cfg(cfg).items() if k != "class_name"})
    real = {k: tuple(v.shape) for k, v in actor.state_dict().items()}
    meta = {"obs_dim": 9, "act_dim": 3, "config": config, "residual_scale": [0.1] * 3}
    assert arch.RULES["residual-ppo"].shapes(meta) == real


def _infos(tensors) -> dict:
    return {k: arch.TensorInfo("F32", tuple(v.shape)) for k, v in tensors.items()}


def _ppo_meta(hidden=lh.PPO_HIDDEN, obs=4, act=2) -> dict:
    return {"policy_class": "residual-ppo", "obs_dim": obs, "act_dim": act,
            "residual_scale": [0.1] * act, "config": {"hidden_dims": list(hidden)}}


def _bc_meta(hidden=lh.PRIOR_HIDDEN, obs=4, act=2) -> dict:
    return {"policy_class": "bc", "obs_dim": obs, "act_dim": act,
            "config": {"hidden_sizes": list(hidden)}}


def test_residual_ppo_is_checked_with_its_prior():
    actor, prior = _infos(lh.ppo_actor_tensors()), _infos(lh.bc_tensors())
    check_architecture("residual-ppo", _ppo_meta(), actor, (_bc_meta(), prior))
    for args, words in [
            ((), "needs its BC prior"),
            (((dict(_bc_meta(), policy_class="residual-sac"), prior),),
             "prior/policy.json names policy class 'residual-sac'"),
            (((_bc_meta([7]), prior),), "the prior's weights' net.0.bias has shape [6], the "
             "network prior/policy.json describes (obs_dim 4, hidden_sizes [7], act_dim 2) "
             "needs [7]"),
            (((_bc_meta(obs=5), prior),), "the prior's weights' net.0.weight has shape"),
            (((dict(_bc_meta(), obs_dim=0), prior),),
             "prior/policy.json's obs_dim must be an integer")]:
        with pytest.raises(ArchitectureError, match=re.escape(words)):
            check_architecture("residual-ppo", _ppo_meta(), actor, *args)
    with pytest.raises(ArchitectureError, match="the weights' mlp.2.bias has shape"):
        check_architecture("residual-ppo", _ppo_meta([8, 9]), actor, (_bc_meta(), prior))
    with pytest.raises(ArchitectureError, match="obs_dim 5 differs from its prior's 4"):
        check_architecture("residual-ppo", _ppo_meta(obs=5),
                           _infos(lh.ppo_actor_tensors(obs=5)), (_bc_meta(), prior))
    with pytest.raises(ArchitectureError, match="residual_scale must list one number"):
        check_architecture("residual-ppo", dict(_ppo_meta(), residual_scale=[0.1]), actor,
                           (_bc_meta(), prior))
    with pytest.raises(ArchitectureError, match="has no prior/ folder"):
        check_architecture("residual-sac", {"config": {"net_arch": lh.TINY_NET}},
                           _infos(lh.sac_actor_tensors()), (_bc_meta(), prior))
    digests = {"policy.safetensors": "a" * 64, "prior/policy.safetensors": "b" * 64}
    with pytest.raises(ArchitectureError, match="policy.json's tensors_sha256 is not"):
        check_architecture("residual-ppo", _ppo_meta(), actor, (_bc_meta(), prior), digests)


def test_the_cap_counts_the_policy_and_its_prior():
    """Each network under the cap, both together over it: refused, from the widths alone."""
    big = [1500, 1400]                               # ≈ 2.1 M parameters each
    with pytest.raises(ArchitectureError, match="policy.json .* prior/policy.json .* describe a "
                                                "network of 4,2"):
        check_architecture("residual-ppo", _ppo_meta(big), {}, (_bc_meta(big), {}))
    over = {"w": arch.TensorInfo("U8", (2_000_001,))}
    with pytest.raises(ArchitectureError, match=r"the weights \(policy and prior\) hold "
                                                "4,000,002 parameters"):
        check_architecture("residual-ppo", _ppo_meta(), over, (_bc_meta(), over))
    with pytest.raises(ArchitectureError, match="hidden_dims .* at most 4,000,000"):
        check_architecture("residual-ppo", _ppo_meta(WIDE), {}, (_bc_meta(), {}))
    with pytest.raises(ArchitectureError, match="prior/policy.json's hidden_sizes .* at most"):
        check_architecture("residual-ppo", _ppo_meta(), {}, (_bc_meta(WIDE), {}))


def test_a_real_residual_ppo_policy_fits_the_caps():
    """The hand tasks' residual-PPO policy at its default architecture (``PPO_REAL``): actor
    117,863 parameters (472,472 bytes), prior 87,808 (352,272 bytes), together 205,671 — the
    suite's largest policy, ≈ 19× under the parameter cap; each file ≈ 70× under the byte
    cap."""
    meta = json.loads((PPO_REAL / "policy.json").read_text())
    prior = json.loads((PPO_REAL / "prior" / "policy.json").read_text())
    actor_n = arch.parameter_count(arch.RULES["residual-ppo"].shapes(meta))
    prior_n = arch.parameter_count(arch.RULES["bc"].shapes(prior))
    assert (actor_n, prior_n) == (117_863, 87_808)
    assert MAX_POLICY_PARAMETERS >= 19 * (actor_n + prior_n)
    # float32 weights (the normaliser's count an int64) plus a header under 2 kB
    assert MAX_WEIGHTS_BYTES >= 70 * (4 * actor_n + 4 + 2_000)


# ------------------------------------------------------------------------ hostile policies
def _only_problem(sub: Path) -> str:
    got, problems = validate_file(sub)
    assert got is None and len(problems) == 1, problems
    assert problems[0][0] == "seeds[0].artifact"
    return problems[0][1]


def test_wide_net_arch_is_refused_without_allocating(submission):
    _with_policy_json(submission, net_arch=WIDE)
    _only_problem(submission)          # imports its modules first: the peak is the check's own
    tracemalloc.start()
    try:
        msg = _only_problem(submission)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert "net_arch [200000, 200000] describes a network of at least 40,000,400,000 " \
           "parameters; at most 4,000,000" in msg
    assert peak < 5 * 2 ** 20, f"validate allocated {peak} bytes"    # 160 GB would be asked
    print(f"200000-wide policy refused by validate: peak traced allocation {peak} bytes")


def _verify_in_a_process(submission, tmp_path, name):
    """`benchmark leaderboard verify` of ``submission`` in a process of its own: the completed
    process and its peak RSS in bytes."""
    secret = tmp_path / "secret"
    secret.write_bytes(b"0123456789abcdef-operator")
    code = ("import resource, sys\n"
            "from resbench.cli import main\n"
            "rc = main(sys.argv[1:])\n"
            "print('maxrss_kib', resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)\n"
            "sys.exit(rc)\n")
    r = subprocess.run([sys.executable, "-c", code, "leaderboard", "verify", str(submission),
                        "--secret-file", str(secret), "--out", str(tmp_path / f"{name}.json")],
                       capture_output=True, text=True, timeout=300,
                       env={**os.environ, "RESBENCH_DEBUG": ""})
    return r, int(r.stdout.split("maxrss_kib")[1]) * 1024


def test_wide_net_arch_exits_2_with_one_line_and_small_rss(submission, tmp_path):
    """`benchmark leaderboard verify` of the 200000-wide policy in its own process: exit 2, one
    line on stderr, and a peak RSS within 256 MiB of the same command on the policy as it was
    (run first, refused for its synthetic task after the same validation: the imports, and any
    cache a fresh checkout builds on first use, are in both) — nothing of the 160 GB network is
    allocated."""
    base, base_rss = _verify_in_a_process(submission, tmp_path, "base")
    assert base.returncode == 2 and "not the benchmark's" in base.stderr, base.stderr
    _with_policy_json(submission, net_arch=WIDE)
    r, rss = _verify_in_a_process(submission, tmp_path, "wide")
    assert r.returncode == 2, (r.stdout, r.stderr)
    assert len(r.stderr.strip().splitlines()) == 1 and "200000" in r.stderr
    assert rss < base_rss + 256 * 2 ** 20, f"verify's peak RSS {rss} bytes, {base_rss} before"
    print(f"200000-wide policy: verify exit 2, peak RSS {rss / 2 ** 20:.0f} MiB "
          f"({base_rss / 2 ** 20:.0f} MiB for the policy as it was)")
    assert not (tmp_path / "wide.json").exists()


def test_shape_mismatch_is_refused_with_the_tensor_named(submission):
    _with_policy_json(submission, net_arch=[8, 16])
    msg = _only_problem(submission)
    assert msg == ("the weights' latent_pi.2.bias has shape [8], the network policy.json "
                   "describes (net_arch [8, 16]) needs [16]")
    _with_policy_json(submission, net_arch=[8, 8], residual_axes="pose")
    assert "log_std.bias has shape [3], the network policy.json describes (net_arch [8, 8]) " \
        "needs [6]" in _only_problem(submission)


def test_other_tensors_or_too_many_parameters_are_refused(submission, tmp_path):
    tensors = lh.sac_actor_tensors()
    tensors["extra"] = np.zeros(2, np.float32)
    p = tmp_path / "w.safetensors"
    save_file(tensors, str(p))
    lh.replace_artifact_file(submission, "policy.safetensors", p.read_bytes())
    assert "hold unknown extra" in _only_problem(submission)
    save_file({"big": np.zeros(MAX_POLICY_PARAMETERS + 1, np.uint8)}, str(p))
    lh.replace_artifact_file(submission, "policy.safetensors", p.read_bytes())
    assert "the weights hold 4,000,001 parameters; at most 4,000,000" in _only_problem(submission)


@pytest.mark.parametrize("field, value", [("buffer_size", 10 ** 9), ("n_critics", 1000),
                                          ("demos", {"n": 10 ** 6})])
def test_other_allocating_fields_are_bounded(submission, field, value):
    _with_policy_json(submission, **{field: value})
    assert "the loader allocates by it" in _only_problem(submission)


def test_a_config_the_class_does_not_know_is_refused(submission):
    _with_policy_json(submission, net_arhc=[8, 8])
    assert "unknown field 'net_arhc'" in _only_problem(submission)
