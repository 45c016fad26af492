"""ACT variants: what runs in training, z = 0 at inference, loss terms."""
import pytest
import torch

from act_policy_node.core.model import ACT, kl_per_dim, loss_terms, masked_l1, sine_positions_2d


def _batch(cfg, b=6, seed=0):
    g = torch.Generator().manual_seed(seed)
    qpos = torch.randn(b, cfg.state_dim, generator=g)
    img = torch.randn(b, len(cfg.camera_names), 3, cfg.image_height_px, cfg.image_width_px,
                      generator=g)
    act = torch.randn(b, cfg.chunk_size_steps, cfg.action_dim, generator=g)
    pad = torch.zeros(b, cfg.chunk_size_steps, dtype=torch.bool)
    pad[0, 5:] = True
    return qpos, img, act, pad


class ZProbe:
    """Records the z fed to the decoder (the input of latent_out_proj)."""

    def __init__(self, model):
        self.zs = []
        model.latent_out_proj.register_forward_hook(lambda m, inp, out: self.zs.append(inp[0]))


@pytest.mark.parametrize("variant", ["no_encoder", "noise"])
def test_encoderless_variants_never_build_or_run_the_encoder(tiny_cfg, variant):
    torch.manual_seed(0)
    cfg = tiny_cfg.replace(variant=variant)
    model = ACT(cfg).train()
    assert not model.has_encoder and not hasattr(model, "vae_encoder")
    assert not any(k.startswith("vae_encoder") for k in model.state_dict())
    probe = ZProbe(model)
    qpos, img, act, pad = _batch(cfg)
    a_hat, mu, logvar = model(qpos, img, act, pad)
    assert mu is None and logvar is None and a_hat.shape == act.shape
    z = probe.zs[-1]
    if variant == "no_encoder":
        assert torch.equal(z, torch.zeros_like(z))
    else:
        assert z.abs().min() > 0 and 0.3 < z.std() < 2.0
        model(qpos, img, act, pad)
        assert not torch.equal(probe.zs[-1], z)  # fresh N(0, I) draws
    terms = loss_terms(cfg, a_hat, act, pad, mu, logvar)
    assert set(terms) == {"l1", "loss"} and terms["loss"] is terms["l1"]


def test_encoder_variant_runs_encoder_in_training_only(tiny_cfg):
    model = ACT(tiny_cfg).train()
    calls = []
    model.vae_encoder.register_forward_hook(lambda *a: calls.append(1))
    probe = ZProbe(model)
    qpos, img, act, pad = _batch(tiny_cfg)
    a_hat, mu, logvar = model(qpos, img, act, pad)
    assert calls == [1] and mu.shape == (6, tiny_cfg.latent_dim)
    assert not torch.equal(probe.zs[-1], torch.zeros_like(probe.zs[-1]))
    model.predict_chunk(qpos, img)
    model(qpos, img)  # no actions -> inference path
    assert calls == [1]


@pytest.mark.parametrize("variant", ["encoder", "no_encoder", "noise"])
def test_inference_uses_z_zero(tiny_cfg, variant):
    cfg = tiny_cfg.replace(variant=variant)
    model = ACT(cfg).eval()
    probe = ZProbe(model)
    qpos, img, _, _ = _batch(cfg)
    out = model.predict_chunk(qpos, img)
    assert torch.equal(probe.zs[-1], torch.zeros(6, cfg.latent_dim))
    with torch.no_grad():
        torch.testing.assert_close(out, model.decode(qpos, img, torch.zeros(6, cfg.latent_dim)))


def test_l1_normalizations():
    a_hat = torch.ones(1, 4, 2)
    act = torch.zeros(1, 4, 2)
    pad = torch.tensor([[False, False, False, True]])
    assert masked_l1(a_hat, act, pad, "original") == pytest.approx(6 / 8)
    assert masked_l1(a_hat, act, pad, "valid_count") == pytest.approx(1.0)


def test_kl_beta_and_free_bits(tiny_cfg):
    mu = torch.tensor([[1.0, 0.0], [1.0, 0.0]])
    logvar = torch.zeros(2, 2)
    torch.testing.assert_close(kl_per_dim(mu, logvar), torch.tensor([0.5, 0.0]))
    a, p = torch.zeros(2, 3, 1), torch.zeros(2, 3, dtype=torch.bool)
    t = loss_terms(tiny_cfg.replace(beta=10.0), a + 1, a, p, mu, logvar)
    assert float(t["kl"]) == pytest.approx(0.5) and float(t["loss"]) == pytest.approx(1 + 5)
    t0 = loss_terms(tiny_cfg.replace(beta=0.0), a + 1, a, p, mu, logvar)
    assert float(t0["loss"]) == pytest.approx(1.0) and float(t0["kl"]) == pytest.approx(0.5)
    fb = loss_terms(tiny_cfg.replace(free_bits_nats=0.4), a + 1, a, p, mu, logvar)
    assert float(fb["kl"]) == pytest.approx(0.5)  # reported before the allowance
    assert float(fb["kl_penalized"]) == pytest.approx(0.1)
    assert float(fb["loss"]) == pytest.approx(1 + 10 * 0.1)


def test_image_positions_shape_and_range():
    pos = sine_positions_2d(4, 5, 32)
    assert pos.shape == (20, 32) and pos.abs().max() <= 1.0
    assert len({tuple(r.tolist()) for r in pos}) == 20  # every cell distinct


def test_parameter_counts_differ_by_the_encoder(tiny_cfg):
    from act_policy_node.core.model import count_parameters
    enc, noenc = ACT(tiny_cfg), ACT(tiny_cfg.replace(variant="no_encoder"))
    assert count_parameters(enc) - count_parameters(noenc) == count_parameters(enc.vae_encoder)


def test_backbone_from_a_local_safetensors_file_with_frozen_norm(tmp_path, tiny_cfg):
    import torchvision
    from safetensors.torch import save_file

    from act_policy_node.core.model import FrozenBatchNorm2d

    torch.manual_seed(1)
    ref = torchvision.models.resnet18(weights=None)
    save_file({k: v.contiguous() for k, v in ref.state_dict().items()}, str(tmp_path / "r18.safetensors"))
    model = ACT(tiny_cfg.replace(backbone_weights=str(tmp_path / "r18.safetensors")))
    assert isinstance(model.backbone.body.bn1, FrozenBatchNorm2d)
    assert torch.equal(model.backbone.body.conv1.weight, ref.conv1.weight)
    assert torch.equal(model.backbone.body.layer4[1].bn2.running_var, ref.layer4[1].bn2.running_var)
    assert not any(p is model.backbone.body.bn1.weight for p in model.parameters())
    with pytest.raises(FileNotFoundError):
        ACT(tiny_cfg.replace(backbone_weights=str(tmp_path / "missing.safetensors")))
