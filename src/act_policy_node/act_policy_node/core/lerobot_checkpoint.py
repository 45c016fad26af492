"""LeRobot ACT checkpoints (a `pretrained_model/` folder) loaded into our ACT, no LeRobot needed.

A LeRobot folder holds `config.json` (`type: act`, features, sizes), `model.safetensors`
(keys under `model.`) and, since LeRobot 0.4, the processor pipelines
`policy_preprocessor.json` / `policy_postprocessor.json` whose normalizer steps keep the
statistics in `<pipeline>_step_<i>_<registry name>.safetensors`. Older folders keep them in
model.safetensors instead (`normalize_inputs.buffer_observation_state.mean`, ...). Both are
read with safetensors/JSON only: nothing is unpickled, and LeRobot is never imported.

The weights map one to one onto our `ACT` (model.py; table `_RENAMES`). What differs from
our own checkpoints, and is reproduced here as LeRobot computes it:
- statistics: per feature from the processor files, normalization (x - mean) / (std + eps)
  with the pipeline's eps (1e-8; ours clips std at 1e-2), unnormalization x * std + mean;
  MIN_MAX / QUANTILES / QUANTILE10 / IDENTITY as LeRobot's normalizer; images are divided
  by 255 and normalized with the checkpoint's per-channel (3, 1, 1) stats (ours: ImageNet);
- the backbone's BatchNorm is frozen (no num_batches_tracked);
- the 2-D sine positions use LeRobot's y / (H + 1e-6) * 2 pi (ours: y / H * 2 pi), and the
  CVAE encoder's stored 1-D table (`vae_encoder_pos_enc`) replaces our recomputed one.
Refused with one line (`LeRobotCheckpointError`): an unknown `type`, a state or action size
other than 14, a missing processor file or statistic, non-finite statistics, tensors whose
names or shapes (read from the safetensors header, before any weights are allocated) do not match
the config, and options our ACT cannot represent (pre_norm, dilation, other backbones).
"""
from __future__ import annotations

import hashlib
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Dict, List, Optional, Sequence

import torch

from .config import PolicyConfig
from .lerobot_stats import (ACTION_KEY, CONFIG, IMAGE_PREFIX, LEGACY_PREFIXES, PREPROCESSOR, ROBOT_DIM,
                            STATE_KEY, WEIGHTS, FeatureNorm, LeRobotCheckpointError,
                            load_tensors, read_json, read_safetensors_header, read_statistics,
                            statistics_files)
from .model import ACT

_LIMITS = {"dim_model": 8192, "n_heads": 256, "dim_feedforward": 65536, "n_encoder_layers": 64,
           "n_decoder_layers": 64, "n_vae_encoder_layers": 64, "latent_dim": 4096,
           "chunk_size": 10000, "n_action_steps": 10000}
# LeRobot name (after `model.`) -> ours, applied in order, first match wins.
_RENAMES = [
    (r"^backbone\.(?!fc\.)", "backbone.body."),
    (r"^encoder\.layers\.(\d+)\.self_attn\.", r"encoder.layers.\1.attn."),
    (r"^encoder\.layers\.(\d+)\.linear([12])\.", r"encoder.layers.\1.ff\2."),
    (r"^encoder\.layers\.", "encoder.layers."),
    (r"^vae_encoder\.layers\.(\d+)\.self_attn\.", r"vae_encoder.encoder.layers.\1.attn."),
    (r"^vae_encoder\.layers\.(\d+)\.linear([12])\.", r"vae_encoder.encoder.layers.\1.ff\2."),
    (r"^vae_encoder\.layers\.", "vae_encoder.encoder.layers."),
    (r"^decoder\.layers\.(\d+)\.multihead_attn\.", r"decoder.\1.cross_attn."),
    (r"^decoder\.layers\.(\d+)\.linear([12])\.", r"decoder.\1.ff\2."),
    (r"^decoder\.layers\.(\d+)\.", r"decoder.\1."),
    (r"^decoder\.norm\.", "decoder_norm."),
    (r"^encoder_robot_state_input_proj\.", "qpos_proj."),
    (r"^encoder_latent_input_proj\.", "latent_out_proj."),
    (r"^encoder_img_feat_input_proj\.", "input_proj."),
    (r"^encoder_1d_feature_pos_embed\.weight$", "extra_pos"),        # (2, d) -> (1, 2, d)
    (r"^decoder_pos_embed\.weight$", "query_embed"),                 # (K, d) -> (1, K, d)
    (r"^action_head\.", "action_head."),
    (r"^vae_encoder_cls_embed\.weight$", "vae_encoder.cls"),         # (1, d) -> (1, 1, d)
    (r"^vae_encoder_robot_state_input_proj\.", "vae_encoder.qpos_proj."),
    (r"^vae_encoder_action_input_proj\.", "vae_encoder.action_proj."),
    (r"^vae_encoder_latent_output_proj\.", "vae_encoder.to_latent."),
    (r"^vae_encoder_pos_enc$", "vae_encoder.pos"),                   # our non-persistent buffer
]
_UNSQUEEZE = ("extra_pos", "query_embed", "vae_encoder.cls")


def is_lerobot_checkpoint(path) -> bool:
    """True for a folder holding LeRobot's config.json and model.safetensors."""
    p = Path(path)
    return p.is_dir() and (p / CONFIG).is_file() and (p / WEIGHTS).is_file()


def our_name(lerobot_key: str) -> Optional[str]:
    """Our state-dict name for a LeRobot `model.` key (given without the prefix), or None."""
    for pattern, repl in _RENAMES:
        if re.match(pattern, lerobot_key):
            return re.sub(pattern, repl, lerobot_key, count=1)
    return None


# ----------------------------------------------------------------------------- config
def _shape(feature, key) -> tuple:
    try:
        return tuple(int(d) for d in feature["shape"])
    except (KeyError, TypeError, ValueError):
        raise LeRobotCheckpointError(f"config.json: feature {key} has no valid shape") from None


def policy_config(lr: dict) -> PolicyConfig:
    """Our PolicyConfig for a LeRobot ACT config.json (refuses what our ACT cannot run)."""
    if lr.get("type") != "act":
        raise LeRobotCheckpointError(f"config.json: policy type {lr.get('type')!r} is not "
                                     "supported (only LeRobot 'act')")
    for key, limit in _LIMITS.items():
        v = lr.get(key)
        if isinstance(v, bool) or not isinstance(v, int) or not 1 <= v <= limit:
            raise LeRobotCheckpointError(f"config.json: {key} must be an integer in [1, {limit}]"
                                         f" (got {v!r})")
    unsupported = {"vision_backbone": "resnet18", "pre_norm": False, "n_obs_steps": 1,
                   "replace_final_stride_with_dilation": False, "feedforward_activation": "relu"}
    for key, want in unsupported.items():
        if lr.get(key, want) != want:
            raise LeRobotCheckpointError(f"config.json: {key}={lr.get(key)!r} is not supported "
                                         f"(only {want!r})")
    inputs, outputs = lr.get("input_features"), lr.get("output_features")
    if not isinstance(inputs, dict) or not isinstance(outputs, dict):
        raise LeRobotCheckpointError("config.json: input_features/output_features missing")
    extra = sorted(k for k in inputs if k != STATE_KEY and not k.startswith(IMAGE_PREFIX))
    if extra:
        raise LeRobotCheckpointError(f"config.json: unsupported input feature(s) {extra}")
    for key, got in ((STATE_KEY, inputs.get(STATE_KEY)), (ACTION_KEY, outputs.get(ACTION_KEY))):
        if got is None or _shape(got, key) != (ROBOT_DIM,):
            have = None if got is None else list(_shape(got, key))
            raise LeRobotCheckpointError(f"config.json: {key} shape {have}, this robot needs "
                                         f"[{ROBOT_DIM}] (bimanual ALOHA)")
    cams = [k[len(IMAGE_PREFIX):] for k in inputs if k.startswith(IMAGE_PREFIX)]
    shapes = {_shape(inputs[IMAGE_PREFIX + c], c) for c in cams}
    if not cams or len(shapes) != 1 or len(next(iter(shapes))) != 3 or next(iter(shapes))[0] != 3:
        raise LeRobotCheckpointError(f"config.json: needs camera images of one (3, H, W) shape "
                                     f"(got {sorted(shapes)})")
    _, h, w = next(iter(shapes))
    if not (1 <= h <= 4096 and 1 <= w <= 4096):
        raise LeRobotCheckpointError(f"config.json: image size {h}x{w} out of range")
    if lr["n_action_steps"] > lr["chunk_size"]:
        raise LeRobotCheckpointError("config.json: n_action_steps exceeds chunk_size")
    coeff = lr.get("temporal_ensemble_coeff")
    if coeff is not None and (isinstance(coeff, bool) or not isinstance(coeff, (int, float))
                              or not math.isfinite(coeff) or lr["n_action_steps"] != 1):
        raise LeRobotCheckpointError("config.json: temporal_ensemble_coeff must be a finite "
                                     "number with n_action_steps 1")
    try:
        return PolicyConfig(
            camera_names=cams, image_height_px=h, image_width_px=w, state_dim=ROBOT_DIM,
            action_dim=ROBOT_DIM, chunk_size_steps=lr["chunk_size"], hidden_dim=lr["dim_model"],
            n_heads=lr["n_heads"], ff_dim=lr["dim_feedforward"], enc_layers=lr["n_encoder_layers"],
            dec_layers=lr["n_decoder_layers"], vae_enc_layers=lr["n_vae_encoder_layers"],
            latent_dim=lr["latent_dim"], dropout=float(lr.get("dropout", 0.1)),
            backbone_norm="frozen", variant="encoder" if lr.get("use_vae", True) else "no_encoder",
            bf16_autocast=False, channels_last=False)
    except (ValueError, TypeError) as exc:
        raise LeRobotCheckpointError(f"config.json: {exc}") from None


# ----------------------------------------------------------------------------- model
def lerobot_sine_positions_2d(height: int, width: int, dim: int) -> torch.Tensor:
    """LeRobot's ACTSinusoidalPositionEmbedding2d as (height*width, dim): like ours
    (model.sine_positions_2d) but coordinates are scaled by 2 pi / (n + 1e-6)."""
    half = dim // 2
    y = torch.arange(1, height + 1, dtype=torch.float32)
    x = torch.arange(1, width + 1, dtype=torch.float32)
    y = y / (y[-1] + 1e-6) * (2 * math.pi)
    x = x / (x[-1] + 1e-6) * (2 * math.pi)
    freq = 10000 ** (2 * (torch.arange(half, dtype=torch.float32) // 2) / half)

    def encode(coord):
        a = coord[:, None] / freq
        return torch.stack((a[:, 0::2].sin(), a[:, 1::2].cos()), dim=2).flatten(1)

    py = encode(y)[:, None, :].expand(height, width, half)
    px = encode(x)[None, :, :].expand(height, width, half)
    return torch.cat((py, px), dim=2).reshape(height * width, dim)


class LeRobotACT(ACT):
    """Our ACT with LeRobot's image position table (everything else is the same network)."""

    def _image_positions(self, h, w, device):
        key = ("lerobot", h, w, str(device))
        if key not in self._pos_cache:
            self._pos_cache[key] = lerobot_sine_positions_2d(h, w, self.cfg.hidden_dim).to(device)
        return self._pos_cache[key]


def map_state_dict(header: Dict[str, tuple], model: torch.nn.Module, where: str) -> Dict[str, str]:
    """{LeRobot key: our key} for every `model.` tensor; refuses unknown, missing or
    mis-shaped tensors (shapes from the safetensors header)."""
    want = dict(model.state_dict())
    if hasattr(model, "vae_encoder"):
        want["vae_encoder.pos"] = model.vae_encoder.pos
    mapping, seen = {}, set()
    for key, (dtype, shape) in header.items():
        if key.startswith(LEGACY_PREFIXES):
            continue
        ours = our_name(key[len("model."):]) if key.startswith("model.") else None
        if ours is None or ours not in want:
            raise LeRobotCheckpointError(f"{where}: unexpected tensor {key} (a different model?)")
        expect = tuple(want[ours].shape)
        if ours in _UNSQUEEZE:
            expect = expect[1:]
        if shape != expect:
            raise LeRobotCheckpointError(f"{where}: {key} has shape {list(shape)}, config.json "
                                         f"implies {list(expect)}")
        if dtype not in ("F32", "BF16", "F16"):
            raise LeRobotCheckpointError(f"{where}: {key} has dtype {dtype} (float expected)")
        mapping[key] = ours
        seen.add(ours)
    missing = sorted(set(want) - seen)
    if missing:
        raise LeRobotCheckpointError(f"{where}: {len(missing)} tensor(s) missing, e.g. {missing[0]}")
    return mapping


@dataclass
class LeRobotCheckpoint:
    """A loaded LeRobot ACT: our model (eval mode), its PolicyConfig, LeRobot's config dict,
    the (un)normalization per feature, LeRobot's execution settings and the identity."""

    model: LeRobotACT
    config: PolicyConfig
    lerobot_config: dict
    state_norm: FeatureNorm
    image_norms: Dict[str, FeatureNorm]
    action_norm: FeatureNorm
    layout: str            # "processor" (LeRobot >= 0.4) or "legacy" (stats in the weights)
    files: List[str]       # the files read, in the order hashed
    sha256: str
    folder: Path

    @property
    def n_action_steps(self) -> int:
        return int(self.lerobot_config["n_action_steps"])

    @property
    def temporal_ensemble_coeff(self) -> Optional[float]:
        c = self.lerobot_config.get("temporal_ensemble_coeff")
        return None if c is None else float(c)


def folder_sha256(folder: Path, files: Sequence[str]) -> str:
    """sha256 over (name, NUL, bytes) of each file read, in the given order."""
    h = hashlib.sha256()
    for name in files:
        h.update(name.encode() + b"\0")
        with open(folder / name, "rb") as f:
            for block in iter(lambda: f.read(1 << 20), b""):
                h.update(block)
    return h.hexdigest()


def lerobot_checkpoint_sha256(folder) -> str:
    """The identity load_lerobot_checkpoint gives the folder (config, weights and statistics
    files), computed without reading a tensor: what the harness records and the audit checks."""
    folder = Path(folder)
    if not is_lerobot_checkpoint(folder):
        raise LeRobotCheckpointError(f"{folder}: not a LeRobot checkpoint folder "
                                     f"({CONFIG} and {WEIGHTS} expected)")
    return folder_sha256(folder, [CONFIG, WEIGHTS] + statistics_files(folder))


def _folder_config(folder: Path):
    """(config.json's mapping, its PolicyConfig) of a LeRobot checkpoint folder; raises
    LeRobotCheckpointError for a folder that is not one or a config that does not read."""
    if not is_lerobot_checkpoint(folder):
        raise LeRobotCheckpointError(f"{folder}: not a LeRobot checkpoint folder "
                                     f"({CONFIG} and {WEIGHTS} expected)")
    lr = read_json(folder / CONFIG)
    return lr, policy_config(lr)


def check_lerobot_folder(folder) -> PolicyConfig:
    """What load_lerobot_checkpoint refuses that can be checked without reading the weights:
    config.json (bounded JSON, `policy_config`), the pipelines (steps, eps) and, in the
    processor layout, every statistic. Returns the PolicyConfig; raises LeRobotCheckpointError.
    (The pre-0.4 layout's statistics live in model.safetensors: checked when it is loaded.)"""
    folder = Path(folder)
    lr, cfg = _folder_config(folder)
    if (folder / PREPROCESSOR).is_file():
        read_statistics(folder, lr, cfg.camera_names, {})
    return cfg


def load_lerobot_checkpoint(folder, device: str = "cpu",
                            cameras: Optional[Sequence[str]] = None) -> LeRobotCheckpoint:
    """Load a LeRobot ACT `pretrained_model/` folder (both layouts) into our ACT.

    `cameras`: the cameras the caller can provide; a checkpoint needing others is refused.
    Raises LeRobotCheckpointError (a ValueError) in one line for anything unusable.
    """
    folder = Path(folder)
    lr, cfg = _folder_config(folder)
    if cameras is not None and set(cfg.camera_names) - set(cameras):
        raise LeRobotCheckpointError(f"{folder}: needs camera(s) {sorted(set(cfg.camera_names) - set(cameras))}"
                                     f", available {sorted(cameras)}")
    header = read_safetensors_header(folder / WEIGHTS)
    with torch.device("meta"):
        shapes_model = LeRobotACT(cfg)
    mapping = map_state_dict(header, shapes_model, WEIGHTS)
    weights = load_tensors(folder / WEIGHTS)
    state, images, action, layout, stat_files = read_statistics(folder, lr, cfg.camera_names, weights)
    model = LeRobotACT(cfg)
    ours = {}
    for key, name in mapping.items():
        t = weights[key].to(torch.float32)
        ours[name] = t[None] if name in _UNSQUEEZE else t
    pos = ours.pop("vae_encoder.pos", None)
    model.load_state_dict(ours, strict=True)
    if pos is not None:
        model.vae_encoder.pos.copy_(pos)
    model.to(device).eval()
    files = [CONFIG, WEIGHTS] + stat_files
    return LeRobotCheckpoint(model, cfg, lr, state, images, action, layout, files,
                             folder_sha256(folder, files), folder)
