"""Checkpoints: exact round trip, identity hash, refusal of bad or pickled files."""
import hashlib
import json
import pickle

import numpy as np
import pytest
import torch

from safetensors.torch import load_file

from act_policy_node.core.checkpoint import (CheckpointError, checkpoint_sha256, export_checkpoint,
                                             load_checkpoint, save_checkpoint)
from act_policy_node.core.model import ACT
from act_policy_node.core.normalization import NormStats


def _norm(cfg):
    return NormStats(np.arange(cfg.state_dim) * 0.1, np.ones(cfg.state_dim),
                     np.zeros(cfg.action_dim), np.full(cfg.action_dim, 2.0))


def _save(tmp_path, cfg, name="ck"):
    torch.manual_seed(0)
    model = ACT(cfg)
    model.train()(torch.zeros(2, cfg.state_dim), torch.randn(2, 1, 3, 24, 32))  # move BN stats
    save_checkpoint(tmp_path / name, model, _norm(cfg), {"seed": 0, "step": 3})
    return model


@pytest.mark.parametrize("variant", ["encoder", "no_encoder"])
def test_round_trip_is_exact(tmp_path, tiny_cfg, variant):
    cfg = tiny_cfg.replace(variant=variant)
    model = _save(tmp_path, cfg)
    loaded = load_checkpoint(tmp_path / "ck.safetensors")
    assert loaded.config == cfg and loaded.config.variant == variant
    want, got = model.state_dict(), loaded.model.state_dict()
    assert want.keys() == got.keys()
    assert all(torch.equal(want[k], got[k]) for k in want)
    np.testing.assert_array_equal(loaded.norm.qpos_mean, _norm(cfg).qpos_mean)
    q, img = torch.randn(3, cfg.state_dim), torch.randn(3, 1, 3, 24, 32)
    assert torch.equal(model.eval().predict_chunk(q, img), loaded.model.predict_chunk(q, img))
    assert loaded.meta["provenance"] == {"seed": 0, "step": 3}


def test_sha256_is_weights_plus_sidecar(tmp_path, tiny_cfg):
    _save(tmp_path, tiny_cfg)
    want = hashlib.sha256((tmp_path / "ck.safetensors").read_bytes()
                          + (tmp_path / "ck.json").read_bytes()).hexdigest()
    assert checkpoint_sha256(tmp_path / "ck") == want == load_checkpoint(tmp_path / "ck.json").sha256


def test_wrong_shapes_are_refused_in_one_line(tmp_path, tiny_cfg):
    _save(tmp_path, tiny_cfg)
    meta = json.loads((tmp_path / "ck.json").read_text())
    meta["config"]["hidden_dim"] = 64
    (tmp_path / "ck.json").write_text(json.dumps(meta))
    with pytest.raises(CheckpointError, match="shape mismatch") as err:
        load_checkpoint(tmp_path / "ck")
    assert "\n" not in str(err.value) and "32) vs config" in str(err.value)


def test_variant_disagreeing_with_weights_is_refused(tmp_path, tiny_cfg):
    _save(tmp_path, tiny_cfg)  # encoder weights
    meta = json.loads((tmp_path / "ck.json").read_text())
    meta["config"]["variant"] = meta["variant"] = "no_encoder"
    (tmp_path / "ck.json").write_text(json.dumps(meta))
    with pytest.raises(CheckpointError, match="unexpected tensor"):
        load_checkpoint(tmp_path / "ck")


class _Payload:
    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return (open, (str(self.marker), "w"))


def test_pickle_disguised_as_safetensors_is_refused_without_running_it(tmp_path, tiny_cfg):
    _save(tmp_path, tiny_cfg)
    marker = tmp_path / "pwned"
    (tmp_path / "ck.safetensors").write_bytes(pickle.dumps(_Payload(marker)))
    with pytest.raises(CheckpointError, match="not a readable safetensors file"):
        load_checkpoint(tmp_path / "ck")
    assert not marker.exists()
    torch.save(ACT(tiny_cfg).state_dict(), tmp_path / "ck.safetensors")  # a torch pickle
    with pytest.raises(CheckpointError, match="safetensors"):
        load_checkpoint(tmp_path / "ck")


def test_missing_and_malformed_sidecars(tmp_path, tiny_cfg):
    with pytest.raises(CheckpointError, match="not found"):
        load_checkpoint(tmp_path / "nope")
    _save(tmp_path, tiny_cfg)
    (tmp_path / "ck.json").write_text("{not json")
    with pytest.raises(CheckpointError, match="not valid JSON"):
        load_checkpoint(tmp_path / "ck")
    with pytest.raises(CheckpointError, match="is a directory"):
        load_checkpoint(tmp_path)


def test_export_stores_parameters_in_bf16_and_loads_back_as_float32(tmp_path, tiny_cfg):
    model = _save(tmp_path, tiny_cfg)
    src_sha = checkpoint_sha256(tmp_path / "ck")
    export_checkpoint(tmp_path / "ck", tmp_path / "zoo" / "ck", "bfloat16", ["make it"])
    stored = load_file(str(tmp_path / "zoo" / "ck.safetensors"))
    params = dict(model.named_parameters())
    buffers = {k: v for k, v in model.state_dict().items() if k not in params}
    assert params and all(stored[k].dtype == torch.bfloat16 for k in params)
    assert buffers and all(torch.equal(stored[k], buffers[k]) for k in buffers)  # BN stats exact
    loaded = load_checkpoint(tmp_path / "zoo" / "ck")
    got = dict(loaded.model.named_parameters())
    for k, v in params.items():
        assert got[k].dtype == torch.float32
        assert torch.equal(got[k], v.detach().to(torch.bfloat16).float())
    assert loaded.meta["export"] == {"source": str(tmp_path / "ck"), "source_sha256": src_sha,
                                     "weights_dtype": "bfloat16", "reproduce": ["make it"]}
    assert loaded.meta["provenance"] == {"seed": 0, "step": 3}
    with pytest.raises(CheckpointError, match="already exists"):  # never overwrites
        export_checkpoint(tmp_path / "ck", tmp_path / "zoo" / "ck")


def test_checkpoint_files_get_the_umask_mode_not_safetensors_0600(tmp_path, tiny_cfg):
    """safetensors creates its files 0600; a zoo shared between users must be readable by them."""
    import os
    old = os.umask(0o022)
    try:
        _save(tmp_path, tiny_cfg)
        export_checkpoint(tmp_path / "ck", tmp_path / "zoo" / "ck")
        os.umask(0o027)
        _save(tmp_path, tiny_cfg, name="ck2")
    finally:
        os.umask(old)
    for path in (tmp_path / "ck.safetensors", tmp_path / "ck.json", tmp_path / "zoo" / "ck.safetensors",
                 tmp_path / "zoo" / "ck.json"):
        assert path.stat().st_mode & 0o777 == 0o644, path
    assert (tmp_path / "ck2.safetensors").stat().st_mode & 0o777 == 0o640
