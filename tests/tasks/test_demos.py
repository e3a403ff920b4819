import numpy as np

from resbench.tasks.block_insertion import BlockInsertionConfig, sample_layout
from resbench.tasks.demos.block_insertion import demonstrate, generate_demos


def test_demos_are_seeded_and_shaped():
    cfg = BlockInsertionConfig()
    a, b = generate_demos(cfg, 5, seed=3), generate_demos(cfg, 5, seed=3)
    assert a.shape == (5, cfg.episode_steps + 1, 7)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, generate_demos(cfg, 5, seed=4))
    assert np.allclose(np.linalg.norm(a[..., 3:], axis=-1), 1.0)


def test_a_demo_starts_at_the_episode_start_pose():
    cfg = BlockInsertionConfig()
    start = sample_layout(cfg, np.random.default_rng(11)).tip_start_in_target
    demo = demonstrate(cfg, np.random.default_rng(11))
    assert np.allclose(demo[0, :3], start.p) and np.allclose(demo[0, 3:], start.q)


def test_demos_vary_broadly_far_from_the_hole_and_agree_at_the_insertion():
    cfg = BlockInsertionConfig()
    d = generate_demos(cfg, 20, seed=0)
    T = cfg.episode_steps
    mid = d[:, T // 4, :3].std(axis=0)
    end = d[:, -1, :3]
    assert mid[:2].max() > 0.02                     # different approach paths (> 2 cm)
    assert end[:, :2].std(axis=0).max() < 0.001     # consistent final insertion (< 1 mm)
    assert np.allclose(end[:, 2].mean(), -cfg.hole_depth, atol=1e-3)
