"""ACT (Action Chunking Transformer) with its CVAE encoder optional.

Shapes: B batch, C cameras, K chunk_size_steps, d hidden_dim, D latent_dim.
Inputs are already normalized: qpos (B, 14) and actions (B, K, 14) z-scored, images
(B, C, 3, H, W) ImageNet-normalized floats (see normalization.py).
"""
from __future__ import annotations

import math
from pathlib import Path

import torch
import torch.nn.functional as F
import torchvision
from torch import nn

from .config import PolicyConfig


# ----------------------------------------------------------------------------- positions
def sinusoid_table(n_positions: int, dim: int) -> torch.Tensor:
    """Fixed 1-D sinusoidal positions (n_positions, dim): sin on even, cos on odd channels."""
    pos = torch.arange(n_positions, dtype=torch.float64)[:, None]
    i = torch.arange(dim, dtype=torch.float64)[None, :]
    angle = pos / torch.pow(10000.0, 2 * torch.div(i, 2, rounding_mode="floor") / dim)
    table = torch.where(i.long() % 2 == 0, torch.sin(angle), torch.cos(angle))
    return table.float()


def sine_positions_2d(height: int, width: int, dim: int) -> torch.Tensor:
    """DETR-style 2-D sine positions for an (height, width) map -> (height*width, dim).

    Half the channels encode y, half x; coordinates 1..n are scaled to (0, 2*pi]; within
    each half, channel pairs (2j, 2j+1) are sin/cos at frequency 10000^(-2j/(dim/2)).
    """
    half = dim // 2
    y = torch.arange(1, height + 1, dtype=torch.float32) / height * 2 * math.pi
    x = torch.arange(1, width + 1, dtype=torch.float32) / width * 2 * math.pi
    freq = torch.pow(10000.0, 2 * (torch.arange(half) // 2).float() / half)

    def encode(coord):  # (n,) -> (n, half)
        a = coord[:, None] / freq
        return torch.stack((a[:, 0::2].sin(), a[:, 1::2].cos()), dim=2).flatten(1)

    py = encode(y)[:, None, :].expand(height, width, half)
    px = encode(x)[None, :, :].expand(height, width, half)
    return torch.cat((py, px), dim=2).reshape(height * width, dim)


# ----------------------------------------------------------------------------- backbone
class FrozenBatchNorm2d(nn.Module):
    """BatchNorm2d with fixed statistics and affine terms (buffers, never trained)."""

    def __init__(self, n: int, eps: float = 1e-5):
        super().__init__()
        self.eps = eps
        self.register_buffer("weight", torch.ones(n))
        self.register_buffer("bias", torch.zeros(n))
        self.register_buffer("running_mean", torch.zeros(n))
        self.register_buffer("running_var", torch.ones(n))

    def _load_from_state_dict(self, state_dict, prefix, *args, **kwargs):
        state_dict.pop(prefix + "num_batches_tracked", None)
        super()._load_from_state_dict(state_dict, prefix, *args, **kwargs)

    def forward(self, x):
        scale = self.weight * (self.running_var + self.eps).rsqrt()
        shift = self.bias - self.running_mean * scale
        return x * scale[None, :, None, None] + shift[None, :, None, None]


class Backbone(nn.Module):
    """torchvision ResNet18 trunk up to layer4 (stride 32, 512 channels); never downloads."""

    out_channels = 512

    def __init__(self, cfg: PolicyConfig):
        super().__init__()
        norm = FrozenBatchNorm2d if cfg.frozen_backbone_norm else nn.BatchNorm2d
        body = torchvision.models.resnet18(weights=None, norm_layer=norm)
        if cfg.backbone_weights is not None:
            load_backbone_weights(body, cfg.backbone_weights)
        body.fc = nn.Identity()  # unused: the trunk stops at layer4
        self.body = body

    def forward(self, x):  # (N, 3, H, W) -> (N, 512, H/32, W/32)
        b = self.body
        x = b.maxpool(b.relu(b.bn1(b.conv1(x))))
        return b.layer4(b.layer3(b.layer2(b.layer1(x))))


def load_backbone_weights(body: nn.Module, path: str) -> None:
    """Load torchvision-named resnet18 weights from a local safetensors file (no pickle)."""
    from safetensors import SafetensorError
    from safetensors.torch import load_file

    if not Path(path).is_file():
        raise FileNotFoundError(f"backbone weights not found: {path}")
    try:
        state = load_file(path)
    except (SafetensorError, OSError, ValueError) as exc:
        raise ValueError(f"backbone weights {path}: not a readable safetensors file ({exc})") from None
    state = {k: v for k, v in state.items() if not k.startswith("fc.")}
    missing, unexpected = body.load_state_dict(state, strict=False)
    missing = [k for k in missing if not k.startswith("fc.")]
    if missing or unexpected:
        raise ValueError(f"backbone weights {path}: missing {missing[:3]} unexpected {unexpected[:3]}")


# ----------------------------------------------------------------------------- transformer
class EncoderLayer(nn.Module):
    """Post-norm self-attention layer; positions are added to queries and keys only."""

    def __init__(self, d, heads, ff, dropout):
        super().__init__()
        self.attn = nn.MultiheadAttention(d, heads, dropout=dropout, batch_first=True)
        self.ff1, self.ff2 = nn.Linear(d, ff), nn.Linear(ff, d)
        self.norm1, self.norm2 = nn.LayerNorm(d), nn.LayerNorm(d)
        self.drop, self.drop1, self.drop2 = (nn.Dropout(dropout) for _ in range(3))

    def forward(self, x, pos, pad_mask=None):  # x, pos: (B, S, d); pad_mask (B, S) True=pad
        q = k = x + pos
        x = self.norm1(x + self.drop1(self.attn(q, k, x, key_padding_mask=pad_mask,
                                                need_weights=False)[0]))
        return self.norm2(x + self.drop2(self.ff2(self.drop(F.relu(self.ff1(x))))))


class DecoderLayer(nn.Module):
    """Post-norm decoder layer: self-attention over queries, cross-attention to memory."""

    def __init__(self, d, heads, ff, dropout):
        super().__init__()
        self.self_attn = nn.MultiheadAttention(d, heads, dropout=dropout, batch_first=True)
        self.cross_attn = nn.MultiheadAttention(d, heads, dropout=dropout, batch_first=True)
        self.ff1, self.ff2 = nn.Linear(d, ff), nn.Linear(ff, d)
        self.norm1, self.norm2, self.norm3 = nn.LayerNorm(d), nn.LayerNorm(d), nn.LayerNorm(d)
        self.drop, self.drop1, self.drop2, self.drop3 = (nn.Dropout(dropout) for _ in range(4))

    def forward(self, tgt, query_pos, memory, memory_pos):
        q = k = tgt + query_pos
        tgt = self.norm1(tgt + self.drop1(self.self_attn(q, k, tgt, need_weights=False)[0]))
        tgt2 = self.cross_attn(tgt + query_pos, memory + memory_pos, memory, need_weights=False)[0]
        tgt = self.norm2(tgt + self.drop2(tgt2))
        return self.norm3(tgt + self.drop3(self.ff2(self.drop(F.relu(self.ff1(tgt))))))


class Encoder(nn.Module):
    def __init__(self, n_layers, d, heads, ff, dropout):
        super().__init__()
        self.layers = nn.ModuleList(EncoderLayer(d, heads, ff, dropout) for _ in range(n_layers))

    def forward(self, x, pos, pad_mask=None):
        for layer in self.layers:
            x = layer(x, pos, pad_mask)
        return x


class CVAEEncoder(nn.Module):
    """q(z | qpos, action chunk): [CLS, proj(qpos), proj(a_1..a_K)] -> (mu, logvar) (B, D)."""

    def __init__(self, cfg: PolicyConfig):
        super().__init__()
        d = cfg.hidden_dim
        self.cls = nn.Parameter(torch.zeros(1, 1, d))
        nn.init.normal_(self.cls)
        self.qpos_proj = nn.Linear(cfg.state_dim, d)
        self.action_proj = nn.Linear(cfg.action_dim, d)
        self.encoder = Encoder(cfg.vae_enc_layers, d, cfg.n_heads, cfg.ff_dim, cfg.dropout)
        self.to_latent = nn.Linear(d, 2 * cfg.latent_dim)
        self.register_buffer("pos", sinusoid_table(cfg.chunk_size_steps + 2, d)[None],
                             persistent=False)

    def forward(self, qpos, actions, is_pad):
        B = qpos.shape[0]
        tokens = torch.cat((self.cls.expand(B, -1, -1), self.qpos_proj(qpos)[:, None],
                            self.action_proj(actions)), dim=1)  # (B, K+2, d)
        pad = torch.cat((torch.zeros(B, 2, dtype=torch.bool, device=qpos.device), is_pad), 1)
        h = self.encoder(tokens, self.pos.expand(B, -1, -1), pad)[:, 0]  # CLS output (B, d)
        mu, logvar = self.to_latent(h).chunk(2, dim=-1)
        return mu, logvar


# ----------------------------------------------------------------------------- ACT
class ACT(nn.Module):
    """ACT with variants `encoder`, `no_encoder`, `noise` (see PolicyConfig.variant).

    `vae_encoder` exists only for the `encoder` variant: the other variants never build it,
    so it is neither run nor stored in their checkpoints.
    """

    def __init__(self, cfg: PolicyConfig):
        super().__init__()
        self.cfg = cfg
        d = cfg.hidden_dim
        self.backbone = Backbone(cfg)
        self.input_proj = nn.Conv2d(Backbone.out_channels, d, kernel_size=1)
        self.qpos_proj = nn.Linear(cfg.state_dim, d)
        self.latent_out_proj = nn.Linear(cfg.latent_dim, d)
        self.extra_pos = nn.Parameter(torch.randn(1, 2, d))  # learned: [z token, qpos token]
        self.encoder = Encoder(cfg.enc_layers, d, cfg.n_heads, cfg.ff_dim, cfg.dropout)
        self.decoder = nn.ModuleList(DecoderLayer(d, cfg.n_heads, cfg.ff_dim, cfg.dropout)
                                     for _ in range(cfg.dec_layers))
        self.decoder_norm = nn.LayerNorm(d)
        self.query_embed = nn.Parameter(torch.randn(1, cfg.chunk_size_steps, d))
        self.action_head = nn.Linear(d, cfg.action_dim)
        # Xavier init of the main transformer, as DETR/ACT; the CVAE encoder keeps PyTorch's
        # default init, as the original builds it outside that transformer.
        for mod in (self.encoder, self.decoder):
            for p in mod.parameters():
                if p.dim() > 1:
                    nn.init.xavier_uniform_(p)
        if cfg.has_encoder:
            self.vae_encoder = CVAEEncoder(cfg)
        self._pos_cache: dict = {}

    @property
    def has_encoder(self) -> bool:
        return hasattr(self, "vae_encoder")

    def backbone_parameters(self):
        return list(self.backbone.parameters())

    def encode(self, qpos, actions, is_pad):
        """Posterior (mu, logvar), each (B, D). Only the `encoder` variant has one."""
        if not self.has_encoder:
            raise RuntimeError(f"variant {self.cfg.variant!r} has no CVAE encoder")
        return self.vae_encoder(qpos, actions, is_pad)

    def _image_positions(self, h, w, device):
        key = (h, w, str(device))
        if key not in self._pos_cache:
            self._pos_cache[key] = sine_positions_2d(h, w, self.cfg.hidden_dim).to(device)
        return self._pos_cache[key]

    def decode(self, qpos, images, z):
        """Predicted normalized action chunk (B, K, action_dim) given the latent z (B, D)."""
        B, C = images.shape[:2]
        x = images.flatten(0, 1)  # (B*C, 3, H, W)
        if self.cfg.channels_last:
            x = x.contiguous(memory_format=torch.channels_last)
        feat = self.input_proj(self.backbone(x))  # (B*C, d, h, w)
        _, d, h, w = feat.shape
        # Cameras side by side along width, as the original: tokens (B, C*h*w, d).
        feat = feat.reshape(B, C, d, h * w).permute(0, 1, 3, 2).reshape(B, C * h * w, d)
        img_pos = self._image_positions(h, w, feat.device).repeat(C, 1)  # (C*h*w, d)
        extra = torch.stack((self.latent_out_proj(z), self.qpos_proj(qpos)), dim=1)  # (B, 2, d)
        tokens = torch.cat((extra, feat), dim=1)
        pos = torch.cat((self.extra_pos.to(feat.dtype).expand(B, -1, -1),
                         img_pos.to(feat.dtype).expand(B, -1, -1)), dim=1)
        memory = self.encoder(tokens, pos)
        query_pos = self.query_embed.expand(B, -1, -1)
        tgt = torch.zeros_like(query_pos)
        for layer in self.decoder:
            tgt = layer(tgt, query_pos, memory, pos)
        return self.action_head(self.decoder_norm(tgt))

    def forward(self, qpos, images, actions=None, is_pad=None, generator=None):
        """Training-style pass. With `actions`, z follows the variant (posterior sample /
        zeros / N(0, I) drawn from `generator`); without, z = 0 (inference).
        Returns (a_hat (B, K, A), mu or None, logvar or None)."""
        B = qpos.shape[0]
        zeros = torch.zeros(B, self.cfg.latent_dim, device=qpos.device, dtype=qpos.dtype)
        mu = logvar = None
        if actions is None:
            z = zeros
        elif self.cfg.variant == "encoder":
            mu, logvar = self.encode(qpos, actions, is_pad)
            eps = torch.randn(mu.shape, generator=generator, device=mu.device, dtype=mu.dtype)
            z = mu + (0.5 * logvar).exp() * eps
        elif self.cfg.variant == "noise":
            z = torch.randn(zeros.shape, generator=generator, device=zeros.device,
                            dtype=zeros.dtype)
        else:
            z = zeros
        return self.decode(qpos, images, z), mu, logvar

    @torch.no_grad()
    def predict_chunk(self, qpos, images):
        """Inference: z = 0 for every variant. Returns (B, K, action_dim) normalized.
        Call on a model in eval mode (load_checkpoint returns one) for dropout off."""
        z = torch.zeros(qpos.shape[0], self.cfg.latent_dim, device=qpos.device, dtype=qpos.dtype)
        return self.decode(qpos, images, z)


# ----------------------------------------------------------------------------- loss
def kl_per_dim(mu, logvar):
    """KL(N(mu, exp(logvar)) || N(0, I)) per latent dim, averaged over the batch -> (D,)."""
    return (-0.5 * (1 + logvar - mu.pow(2) - logvar.exp())).mean(0)


def masked_l1(a_hat, actions, is_pad, normalization="original"):
    """L1 over non-padded entries. `original`: masked sum / all B*K*A entries (padding in the
    denominator, as tonyzhaozh/act); `valid_count`: masked sum / non-padded entries."""
    valid = (~is_pad).unsqueeze(-1).to(a_hat.dtype)  # (B, K, 1)
    err = (a_hat - actions).abs() * valid
    if normalization == "original":
        return err.mean()
    return err.sum() / (valid.sum() * a_hat.shape[-1]).clamp_min(1)


def loss_terms(cfg: PolicyConfig, a_hat, actions, is_pad, mu=None, logvar=None):
    """Loss dict: l1, kl (before the free-bits allowance, nats), kl_penalized, loss.

    encoder: loss = l1 + beta * sum_d max(KL_d - free_bits, 0); otherwise loss = l1.
    """
    l1 = masked_l1(a_hat.float(), actions.float(), is_pad, cfg.l1_normalization)
    out = {"l1": l1}
    if mu is not None:
        kld = kl_per_dim(mu.float(), logvar.float())
        out["kl"] = kld.sum()
        out["kl_penalized"] = (kld - cfg.free_bits_nats).clamp_min(0).sum()
        out["loss"] = l1 + cfg.beta * out["kl_penalized"]
    else:
        out["loss"] = l1
    return out


def count_parameters(module: nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())
