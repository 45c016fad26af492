"""PolicyConfig: every choice that defines an ACT model, its loss and its training run.

One dataclass, loaded from `config/policy/<preset>.yaml` and optionally overridden by
`key=value` strings (values parsed as YAML, so `beta=0`, `camera_names=[top]` work), with the
harness's one config loader (act_sim_node.core.typed_config: unknown keys and wrong types are
refused by name; floats must be finite). Checkpoint sidecars store `to_dict()` and are read
back with `config_from_dict`.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any, Iterable, List, Mapping, Optional

from act_sim_node.core.typed_config import (ConfigError, build_config, check_fields, load_config_file,
                                            parse_overrides)

VARIANTS = ("encoder", "no_encoder", "noise")
L1_NORMALIZATIONS = ("original", "valid_count")
SPLITS = ("original", "all")
BACKBONE_NORMS = ("auto", "batch", "frozen")

# Fields that may change between an interrupted run and its resumption: they change the
# schedule or the bookkeeping, never the trajectory of the weights.
RESUMABLE_FIELDS = ("steps", "val_every_steps", "checkpoint_every_steps", "num_workers")


@dataclass
class PolicyConfig:
    """ACT model, loss and training settings.

    Robot and images:
        camera_names: cameras fed to the backbone, in order; ACT uses ["top"].
        image_height_px, image_width_px: size images are resized to before the backbone (px).
        state_dim: joint-state (qpos) size, 14 for bimanual ALOHA (rad; grippers 0..1).
        action_dim: action size, 14 (same units as qpos).
        chunk_size_steps: actions predicted per query (control steps of 0.02 s).
    Network:
        hidden_dim: transformer width d (tokens are (B, S, d)).
        n_heads: attention heads; hidden_dim must be divisible by it.
        ff_dim: feed-forward inner width of every transformer layer.
        enc_layers: transformer encoder layers over [z token, qpos token, image tokens].
        dec_layers: decoder layers over the chunk queries (original: 7 configured, 1 used).
        vae_enc_layers: CVAE encoder layers over [CLS, qpos, action chunk].
        latent_dim: size of the diagonal-Gaussian latent z.
        dropout: dropout probability in every transformer layer.
        backbone: torchvision backbone name; only "resnet18".
        backbone_weights: path to a local safetensors file with torchvision resnet18 weights,
            or None to train from scratch. Never downloaded.
        backbone_norm: "batch" (trainable BatchNorm), "frozen" (fixed BatchNorm statistics, as
            the original with pretrained weights), or "auto" (frozen iff weights are given).
    Variant and loss:
        variant: "encoder" (CVAE), "no_encoder" (no encoder, z = 0, L1 only) or "noise"
            (no encoder, z ~ N(0, I) in training, L1 only). z = 0 at inference for all.
        beta: KL weight for the encoder variant (>= 0; ignored by the other variants).
        free_bits_nats: per-dimension KL allowance (nats); KL_d below it is not penalized.
        l1_normalization: "original" (masked L1 averaged over ALL entries, padding included)
            or "valid_count" (divided by the number of non-padded entries).
    Optimization:
        lr, lr_backbone: AdamW learning rates of the non-backbone and backbone parameters.
        weight_decay: AdamW weight decay.
        batch_size: items (episode, start step) per optimizer step.
        bf16_autocast: bfloat16 autocast for forward passes (CPU or GPU).
        channels_last: channels_last memory format for the backbone input.
    Data and schedule:
        split: "original" (80/20 by permutation under split_seed) or "all" (no validation).
        split_seed: seed of the split permutation, independent of `seed` (original: 1).
        train_fraction: fraction of episodes used for training in the "original" split.
        num_workers: DataLoader worker processes (0 = load in the main process).
        steps: optimizer steps of the run.
        val_every_steps: validation interval in steps (0 = only at the end).
        val_starts_per_episode: fixed start steps drawn per validation episode.
        checkpoint_every_steps: periodic checkpoint interval in steps (0 = none).
        seed: training seed (init, data order, dropout, latent sampling).
        deterministic: torch.use_deterministic_algorithms (warn-only) for repeatable runs.
    """

    camera_names: List[str] = field(default_factory=lambda: ["top"])
    image_height_px: int = 480
    image_width_px: int = 640
    state_dim: int = 14
    action_dim: int = 14
    chunk_size_steps: int = 100

    hidden_dim: int = 512
    n_heads: int = 8
    ff_dim: int = 3200
    enc_layers: int = 4
    dec_layers: int = 1
    vae_enc_layers: int = 4
    latent_dim: int = 32
    dropout: float = 0.1
    backbone: str = "resnet18"
    backbone_weights: Optional[str] = None
    backbone_norm: str = "auto"

    variant: str = "encoder"
    beta: float = 10.0
    free_bits_nats: float = 0.0
    l1_normalization: str = "original"

    lr: float = 1e-5
    lr_backbone: float = 1e-5
    weight_decay: float = 1e-4
    batch_size: int = 8
    bf16_autocast: bool = False
    channels_last: bool = False

    split: str = "original"
    split_seed: int = 1
    train_fraction: float = 0.8
    num_workers: int = 0
    steps: int = 10000
    val_every_steps: int = 500
    val_starts_per_episode: int = 4
    checkpoint_every_steps: int = 1000
    seed: int = 0
    deterministic: bool = True

    def __post_init__(self):
        check_fields(self)   # types: int, float (finite), bool, str, list as annotated
        bad = []
        positive = ("image_height_px", "image_width_px", "state_dim", "action_dim",
                    "chunk_size_steps", "hidden_dim", "n_heads", "ff_dim", "enc_layers",
                    "dec_layers", "vae_enc_layers", "latent_dim", "batch_size", "steps",
                    "val_starts_per_episode")
        bad += [f"{n} must be > 0 (got {getattr(self, n)})" for n in positive
                if getattr(self, n) <= 0]
        nonneg = ("beta", "free_bits_nats", "lr", "lr_backbone", "weight_decay", "num_workers",
                  "val_every_steps", "checkpoint_every_steps")
        bad += [f"{n} must be >= 0 (got {getattr(self, n)})" for n in nonneg
                if getattr(self, n) < 0]
        if self.hidden_dim % self.n_heads:
            bad.append(f"hidden_dim ({self.hidden_dim}) must be divisible by n_heads "
                       f"({self.n_heads})")
        if self.hidden_dim % 2:
            bad.append(f"hidden_dim ({self.hidden_dim}) must be even (sinusoidal positions)")
        if not 0.0 <= self.dropout < 1.0:
            bad.append(f"dropout must be in [0, 1) (got {self.dropout})")
        if not 0.0 < self.train_fraction < 1.0:
            bad.append(f"train_fraction must be in (0, 1) (got {self.train_fraction})")
        for name, allowed in (("variant", VARIANTS), ("l1_normalization", L1_NORMALIZATIONS),
                              ("split", SPLITS), ("backbone_norm", BACKBONE_NORMS),
                              ("backbone", ("resnet18",))):
            if getattr(self, name) not in allowed:
                bad.append(f"{name} must be one of {list(allowed)} (got {getattr(self, name)!r})")
        if not self.camera_names or not all(self.camera_names):
            bad.append(f"camera_names must be a non-empty list of names (got {self.camera_names})")
        if bad:
            raise ConfigError("PolicyConfig: " + "; ".join(bad))

    @property
    def has_encoder(self) -> bool:
        """True when the CVAE encoder exists (only the `encoder` variant)."""
        return self.variant == "encoder"

    @property
    def frozen_backbone_norm(self) -> bool:
        if self.backbone_norm == "auto":
            return self.backbone_weights is not None
        return self.backbone_norm == "frozen"

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    def replace(self, **changes) -> "PolicyConfig":
        return config_from_dict({**self.to_dict(), **changes})


def config_from_dict(values: Mapping[str, Any], source: str = "policy config") -> PolicyConfig:
    """Build a PolicyConfig from a mapping (a checkpoint sidecar's "config"); unknown keys and
    wrong types are a ConfigError (a ValueError) naming them."""
    return build_config(PolicyConfig, values, source)


def load_config(path, overrides: Iterable[str] = (), **explicit: Any) -> PolicyConfig:
    """Load a preset YAML (None = the defaults), then apply `key=value` overrides, then
    explicit keyword values (keywords whose value is None are skipped; the CLI's flags).
    Raises ConfigError (a ValueError) naming the file and key."""
    values = {**parse_overrides(overrides), **{k: v for k, v in explicit.items() if v is not None}}
    return load_config_file(PolicyConfig, path, values, None if path is not None else "policy config")


__all__ = ["PolicyConfig", "ConfigError", "config_from_dict", "load_config", "parse_overrides",
           "VARIANTS", "L1_NORMALIZATIONS", "SPLITS", "BACKBONE_NORMS", "RESUMABLE_FIELDS"]
