"""PolicyConfig loading/validation and the HDF5 dataset: stats, split, items."""
import numpy as np
import pytest
import torch
from policy_test_utils import REPO_ROOT, write_dataset

from act_policy_node.core.config import load_config, parse_overrides
from act_policy_node.core.normalization import NormStats, preprocess_images
from act_policy_node.training.dataset import (BatchPlan, ChunkDataset, EpisodeStore,
                                              dataset_hash, fixed_items, split_episodes)


def test_presets_load_and_differ():
    paper = load_config(REPO_ROOT / "config/policy/paper.yaml")
    cpu = load_config(REPO_ROOT / "config/policy/cpu.yaml")
    assert (paper.hidden_dim, paper.n_heads, paper.ff_dim, paper.enc_layers) == (512, 8, 3200, 4)
    assert (paper.dec_layers, paper.latent_dim, paper.chunk_size_steps, paper.beta) == (1, 32, 100, 10)
    assert (paper.image_height_px, paper.image_width_px, paper.lr, paper.batch_size) == (480, 640, 1e-5, 8)
    assert (cpu.hidden_dim, cpu.ff_dim, cpu.image_height_px, cpu.image_width_px) == (256, 1024, 120, 160)
    assert cpu.lr == 1e-4 and cpu.bf16_autocast


def test_bad_fields_are_named(tmp_path):
    with pytest.raises(ValueError, match="hidden_dim"):
        load_config(None, ["hidden_dim=30", "n_heads=8"])
    with pytest.raises(ValueError, match="variant"):
        load_config(None, variant="vae")
    with pytest.raises(ValueError, match=r"unknown key\(s\) hiden_dim for PolicyConfig"):
        load_config(None, ["hiden_dim=3"])
    with pytest.raises(ValueError, match="batch_size: expected an integer, got 'abc'"):
        load_config(None, ["batch_size=abc"])
    with pytest.raises(ValueError, match="lr: expected a finite number"):
        load_config(None, ["lr=.nan"])
    bad = tmp_path / "bad.yaml"
    bad.write_text("hidden_dim: [1, 2\nbeta: 3\n")
    with pytest.raises(ValueError, match="malformed YAML"):
        load_config(bad)
    with pytest.raises(ValueError, match="missing.yaml: no such config file"):
        load_config(tmp_path / "missing.yaml")


def test_overrides_are_typed():
    o = parse_overrides(["beta=0", "lr=1e-4", "camera_names=[top, angle]", "bf16_autocast=false"])
    cfg = load_config(None, [f"{k}={v}" for k, v in [("beta", 0), ("lr", "1e-4")]])
    assert o["camera_names"] == ["top", "angle"] and o["bf16_autocast"] is False
    assert cfg.beta == 0.0 and cfg.lr == 1e-4 and isinstance(cfg.lr, float)


def test_norm_stats_over_all_episodes_with_std_clip():
    q = [np.zeros((5, 2)), np.ones((5, 2))]
    a = [np.full((5, 2), 3.0), np.full((5, 2), 3.0)]
    s = NormStats.from_arrays(q, a)
    np.testing.assert_allclose(s.qpos_mean, 0.5)
    np.testing.assert_allclose(s.qpos_std, 0.5)
    np.testing.assert_allclose(s.action_std, 1e-2)  # constant -> clipped
    back = NormStats.from_dict(s.to_dict())
    np.testing.assert_array_equal(back.action_mean, s.action_mean)


def test_images_resized_and_imagenet_normalized():
    img = np.full((2, 30, 40, 3), 255, np.uint8)
    x = preprocess_images(img, 24, 32)
    assert x.shape == (2, 3, 24, 32)
    torch.testing.assert_close(x[0, :, 0, 0], (1 - torch.tensor([0.485, 0.456, 0.406]))
                               / torch.tensor([0.229, 0.224, 0.225]))


def test_split_original_is_the_seed_1_permutation():
    train, val = split_episodes(50, "original", 1)
    perm = np.random.RandomState(1).permutation(50)
    assert train == list(perm[:40]) and val == list(perm[40:])
    assert split_episodes(5, "all") == ([0, 1, 2, 3, 4], [])


def test_items_padded_at_the_end(tmp_path, tiny_cfg):
    data = write_dataset(tmp_path / "d", n_episodes=2, steps=10)
    store = EpisodeStore(data, ["top"])
    ds = ChunkDataset(store, store.norm_stats(), tiny_cfg)  # chunk 8
    item = ds[(1, 6)]
    assert item["image"].shape == (1, 3, 24, 32)
    assert item["is_pad"].tolist() == [False] * 4 + [True] * 4
    assert (item["action"][4:] == 0).all()
    want = store.norm_stats().normalize_action(store.action[1][6:10])
    np.testing.assert_allclose(item["action"][:4].numpy(), want, rtol=1e-5, atol=1e-6)


def test_batch_plan_is_a_function_of_seed_and_step():
    a, b = BatchPlan([0, 2, 3], [10, 10, 10, 10], 4, seed=3), BatchPlan([0, 2, 3], [10] * 4, 4, 3)
    assert [a.batch(s) for s in range(5)] == [b.batch(s) for s in reversed(range(5))][::-1]
    assert {ep for s in range(3) for ep, _ in a.batch(s)} == {0, 2, 3}
    assert fixed_items([1], [10, 10], 3, 0) == fixed_items([1], [10, 10], 3, 0)


def test_dataset_hash_from_manifest_or_files(tmp_path):
    with_manifest = write_dataset(tmp_path / "a", n_episodes=2, steps=4)
    without = write_dataset(tmp_path / "b", n_episodes=2, steps=4, manifest=False)
    assert dataset_hash(with_manifest) == "ab" * 32
    h = dataset_hash(without)
    assert len(h) == 64 and h == dataset_hash(without)
    with pytest.raises(FileNotFoundError):
        EpisodeStore(tmp_path / "nothing", ["top"])
    with pytest.raises(ValueError, match="camera 'angle' missing"):
        EpisodeStore(with_manifest, ["angle"])
