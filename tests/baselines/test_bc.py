"""Behaviour cloning: it fits a known map, is deterministic, and its checkpoints round-trip."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from resbench.baselines.priors.bc_checkpoint import load_bc
from resbench.baselines.priors.bc_policy import BcConfig
from resbench.baselines.priors.bc_training import train_bc
from resbench.core.config import ConfigError, apply_overrides

SMALL = BcConfig(hidden_sizes=(64, 64), batch_size=64, epochs=40, learning_rate=3e-3,
                 val_fraction=0.2)


def linear_data(seed: int = 0, n_episodes: int = 20, T: int = 50):
    """a = W o + b with o on very different scales (the normalizer has work to do)."""
    g = np.random.default_rng(seed)
    W, b = g.normal(size=(3, 6)), g.normal(size=3)
    scale = np.array([1.0, 10.0, 0.1, 1.0, 5.0, 0.5])
    obs = g.normal(size=(n_episodes * T, 6)) * scale + g.normal(size=6)
    actions = (obs / scale) @ W.T + b
    return obs, actions, np.repeat(np.arange(n_episodes), T)


def test_fits_a_linear_map_to_a_small_validation_error():
    obs, actions, ep = linear_data()
    res = train_bc(obs, actions, SMALL, np.random.default_rng(0), episode_ids=ep,
                   dataset_id="abcd")
    assert len(res.train_mse) == len(res.val_mse) == SMALL.epochs
    # losses are in standardised target units: predicting the mean action scores 1.0
    assert res.val_mse[-1] < 0.01
    assert res.train_mse[-1] < 0.1 * res.train_mse[0]  # the loss goes down
    assert len(res.val_episodes) == 4 and not set(res.val_episodes) & set(res.train_episodes)
    assert sorted(res.val_episodes + res.train_episodes) == list(range(20))
    # the normalizer comes from the training episodes only
    train_rows = np.isin(ep, res.train_episodes)
    assert np.allclose(res.policy.obs_mean.numpy(), obs[train_rows].mean(0), rtol=1e-5,
                       atol=1e-5)
    # act: single and batched observations agree with the validation targets
    val_rows = np.flatnonzero(~train_rows)
    a = res.policy.act(obs[val_rows])
    assert a.shape == (len(val_rows), 3) and a.dtype == np.float32
    assert np.allclose(res.policy.act(obs[val_rows[0]]), a[0], atol=1e-6)
    std = res.policy.target_std.numpy()
    assert np.mean(((a - actions[val_rows]) / std) ** 2) == pytest.approx(res.val_mse[-1],
                                                                          rel=1e-3)
    assert np.mean((a - actions[val_rows]) ** 2) < 0.01 * actions.var(axis=0).mean()


def test_same_rng_gives_the_same_weights_and_another_rng_other_weights():
    obs, actions, ep = linear_data(n_episodes=5, T=20)
    cfg = BcConfig(hidden_sizes=(16,), epochs=3, batch_size=16)
    runs = [train_bc(obs, actions, cfg, np.random.default_rng(s), episode_ids=ep)
            for s in (7, 7, 8)]
    sd = [r.policy.state_dict() for r in runs]
    assert all(torch.equal(sd[0][k], sd[1][k]) for k in sd[0])
    assert runs[0].train_mse == runs[1].train_mse and runs[0].val_episodes == runs[1].val_episodes
    assert not torch.equal(sd[0]["net.0.weight"], sd[2]["net.0.weight"])


def test_checkpoints_round_trip_to_identical_outputs(tmp_path):
    obs, actions, ep = linear_data(n_episodes=5, T=20)
    cfg = BcConfig(hidden_sizes=(16, 8), activation="tanh", epochs=4, batch_size=32,
                   checkpoint_epochs=(2,))
    res = train_bc(obs, actions, cfg, np.random.default_rng(1), out_dir=tmp_path,
                   episode_ids=ep, dataset_id="0123456789abcdef",
                   action_low=np.full(3, -0.5), action_high=np.full(3, 0.5))
    assert res.checkpoints == {2: tmp_path / "epoch_2", 4: tmp_path / "epoch_4"}
    loaded = load_bc(tmp_path / "epoch_4")
    assert np.array_equal(loaded.act(obs), res.policy.act(obs))
    assert np.abs(loaded.act(obs)).max() <= 0.5  # the clip bounds travel with the weights
    assert loaded.config == cfg
    meta = json.loads((tmp_path / "epoch_2" / "policy.json").read_text())
    assert meta["epoch"] == 2 and meta["dataset_id"] == "0123456789abcdef"
    assert meta["episodes"] == {"train": res.train_episodes, "val": res.val_episodes}
    t = torch.from_numpy(obs.astype(np.float32))
    with torch.no_grad():   # unclipped outputs: two epochs, two networks
        assert not torch.equal(load_bc(tmp_path / "epoch_2")(t), loaded(t))


def test_a_damaged_checkpoint_is_a_clear_error(tmp_path):
    obs, actions, _ = linear_data(n_episodes=2, T=10)
    cfg = BcConfig(hidden_sizes=(8,), epochs=1, val_fraction=0.0)
    train_bc(obs, actions, cfg, np.random.default_rng(0), out_dir=tmp_path)
    d = tmp_path / "epoch_1"
    (d / "policy.safetensors").write_bytes((d / "policy.safetensors").read_bytes()[:-4])
    with pytest.raises(ValueError, match="does not match policy.json"):
        load_bc(d)
    (d / "policy.json").unlink()
    with pytest.raises(ValueError, match=r"policy.json: missing — .* is not a BC checkpoint"):
        load_bc(d)
    with pytest.raises(ValueError, match="not a BC checkpoint"):
        load_bc(tmp_path / "nowhere")


@pytest.mark.parametrize("change, message", [
    (dict(hidden_sizes=()), "hidden_sizes"),
    (dict(activation="gelu"), "activation"),
    (dict(learning_rate=0.0), "learning_rate"),
    (dict(val_fraction=1.0), "val_fraction"),
    (dict(checkpoint_epochs=(5, 3)), "checkpoint_epochs"),
    (dict(checkpoint_epochs=(200,)), r"checkpoint_epochs must be increasing integers in 1..150"),
])
def test_config_range_checks(change, message):
    with pytest.raises(ValueError, match=message):
        BcConfig(**change)


def test_config_overrides_are_strict():
    with pytest.raises(ConfigError, match="Did you mean epochs"):
        apply_overrides(BcConfig(), {"epoch": 3})


def test_too_few_episodes_for_a_validation_split():
    obs, actions, ep = linear_data(n_episodes=1, T=10)
    with pytest.raises(ValueError, match="too few to hold out"):
        train_bc(obs, actions, BcConfig(epochs=1), np.random.default_rng(0), episode_ids=ep)


def test_relative_targets_fit_the_offset_from_the_held_position():
    """Actions a = o[0:2] + (0.3, -0.2) o[2]: relative to hold_index (0, 1) the target is
    linear in o[2] alone; ``act`` adds the held position back."""
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(2000, 3)).astype(np.float32)
    actions = obs[:, :2] + np.outer(obs[:, 2], [0.3, -0.2]).astype(np.float32)
    cfg = BcConfig(hidden_sizes=(32,), epochs=40, batch_size=64)
    res = train_bc(obs, actions, cfg, np.random.default_rng(1), hold_index=np.array([0, 1]))
    probe = np.array([[5.0, -4.0, 1.0]], dtype=np.float32)  # far outside the data in o[0:2]
    np.testing.assert_allclose(res.policy.act(probe)[0], [5.3, -4.2], atol=0.15)
    absolute = train_bc(obs, actions, cfg, np.random.default_rng(1))
    assert np.abs(absolute.policy.act(probe)[0] - [5.3, -4.2]).max() > 0.5  # what it fixes
    with pytest.raises(ValueError, match="hold_index"):
        res.policy.set_hold_index(np.array([0, 7]))
