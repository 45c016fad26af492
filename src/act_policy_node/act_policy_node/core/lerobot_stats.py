"""Files and normalization statistics of LeRobot ACT folders (see lerobot_checkpoint.py).

Pure safetensors/JSON reading (no pickle, no LeRobot import): the safetensors header check,
the processor pipelines' normalizer steps (LeRobot >= 0.4) or the pre-0.4 buffers inside
model.safetensors, and `FeatureNorm`, LeRobot's (un)normalization of one feature.

Every JSON file (config.json, the pipelines, the safetensors header) is read within the size
and nesting bounds of act_sim_node/core/safe_files.py and must be an object. A pipeline step's
`eps` must be a number in (0, MAX_EPS]; every statistic finite with |value| <= MAX_ABS_STATISTIC
(a std, max or upper quantile of 3e38 would unnormalize actions to inf), a std not negative.
"""
from __future__ import annotations

import struct
from dataclasses import dataclass
from pathlib import Path
from typing import Dict, Optional, Sequence

import numpy as np
import torch
from safetensors import SafetensorError
from safetensors.torch import load_file

from act_sim_node.core import safe_files

from .errors import CheckpointError

CONFIG, WEIGHTS = "config.json", "model.safetensors"
PREPROCESSOR, POSTPROCESSOR = "policy_preprocessor.json", "policy_postprocessor.json"
ROBOT_DIM = 14
STATE_KEY, ACTION_KEY, IMAGE_PREFIX = "observation.state", "action", "observation.images."
_MODES = {"MEAN_STD": ("mean", "std"), "MIN_MAX": ("min", "max"), "QUANTILES": ("q01", "q99"),
          "QUANTILE10": ("q10", "q90"), "IDENTITY": ()}
_PASSIVE_STEPS = ("rename_observations_processor", "to_batch_processor", "device_processor")
_MAX_HEADER = 1 << 24  # bytes of safetensors JSON header we accept
LEGACY_PREFIXES = ("normalize_inputs.", "normalize_targets.", "unnormalize_outputs.")
MAX_EPS = 1.0                # a normalizer's eps (LeRobot's default 1e-8)
MAX_ABS_STATISTIC = 1e6      # |mean|, |std|, |min|, |max|, |quantile| (rad, m, pixel / 255)


class LeRobotCheckpointError(CheckpointError):
    """A LeRobot folder that cannot be served (one line, naming what is wrong)."""



# ----------------------------------------------------------------------------- files
def read_safetensors_header(path: Path) -> Dict[str, tuple]:
    """{name: (dtype, shape)} from a safetensors file's header only (no tensor is read)."""
    try:
        size = path.stat().st_size
        with open(path, "rb") as f:
            raw = f.read(8)
            n = struct.unpack("<Q", raw)[0] if len(raw) == 8 else -1
            if not 0 < n <= min(_MAX_HEADER, size - 8):
                raise ValueError("bad header length")
            header = safe_files.parse_json(f.read(n).decode("utf-8"), str(path), LeRobotCheckpointError)
        if not isinstance(header, dict):
            raise ValueError("the header is not a JSON object")
        out = {}
        for name, info in header.items():
            if name == "__metadata__":
                continue
            begin, end = info["data_offsets"]
            if not 0 <= begin <= end <= size - 8 - n:
                raise ValueError(f"tensor {name} lies outside the file")
            out[name] = (str(info["dtype"]), tuple(int(d) for d in info["shape"]))
        return out
    except LeRobotCheckpointError:
        raise
    except (OSError, ValueError, KeyError, TypeError, UnicodeDecodeError) as exc:
        raise LeRobotCheckpointError(f"{path}: not a readable safetensors file ({exc})") from None


def load_tensors(path: Path) -> Dict[str, torch.Tensor]:
    read_safetensors_header(path)
    try:
        return load_file(str(path))
    except (SafetensorError, OSError, ValueError, RuntimeError) as exc:
        raise LeRobotCheckpointError(f"{path}: unreadable ({str(exc).splitlines()[0]})") from None


def read_json(path: Path) -> dict:
    """The JSON object of `path`, within safe_files' size and nesting bounds (one line else)."""
    if not path.is_file():
        raise LeRobotCheckpointError(f"{path} is missing")
    value = safe_files.read_json(path, LeRobotCheckpointError)
    if not isinstance(value, dict):
        raise LeRobotCheckpointError(f"{path}: expected a JSON object, got {type(value).__name__}")
    return value



# ----------------------------------------------------------------------------- statistics
@dataclass(frozen=True)
class FeatureNorm:
    """LeRobot's (un)normalization of one feature: mode and its two statistics (float32
    tensors shaped like the feature, (3, 1, 1) for images), eps as the pipeline's."""

    key: str
    mode: str
    a: Optional[torch.Tensor] = None  # mean / min / q01 / q10
    b: Optional[torch.Tensor] = None  # std / max / q99 / q90
    eps: float = 1e-8

    def normalize(self, x: torch.Tensor) -> torch.Tensor:
        if self.mode == "IDENTITY":
            return x
        if self.mode == "MEAN_STD":
            return (x - self.a) / (self.b + self.eps)
        return 2 * (x - self.a) / self._range(x) - 1

    def unnormalize(self, x: torch.Tensor) -> torch.Tensor:
        if self.mode == "IDENTITY":
            return x
        if self.mode == "MEAN_STD":
            return x * self.b + self.a
        return (x + 1) / 2 * self._range(x) + self.a

    def _range(self, x):
        d = self.b - self.a
        return torch.where(d == 0, torch.tensor(self.eps, dtype=x.dtype), d)


def _feature_norm(key, mode, stats, want_shape, eps, where) -> FeatureNorm:
    if not isinstance(mode, str) or mode not in _MODES:
        raise LeRobotCheckpointError(f"{where}: normalization mode {mode!r} for {key} unknown")
    names = _MODES[mode]
    if not names:
        return FeatureNorm(key, mode, eps=eps)
    got = []
    for name in names:
        t = stats.get(f"{key}.{name}")
        if t is None:
            raise LeRobotCheckpointError(f"{where}: statistic {key}.{name} is missing")
        t = t.to(torch.float32)
        if t.numel() != int(np.prod(want_shape)):
            raise LeRobotCheckpointError(f"{where}: {key}.{name} has shape {tuple(t.shape)}, "
                                         f"expected {want_shape}")
        if not torch.isfinite(t).all():
            raise LeRobotCheckpointError(f"{where}: {key}.{name} is not finite")
        if t.abs().max() > MAX_ABS_STATISTIC:
            raise LeRobotCheckpointError(f"{where}: {key}.{name} has a value of magnitude "
                                         f"{float(t.abs().max()):.3g}, over the bound {MAX_ABS_STATISTIC:g}")
        if name == "std" and (t < 0).any():
            raise LeRobotCheckpointError(f"{where}: {key}.std has a negative value")
        got.append(t.reshape(want_shape))
    return FeatureNorm(key, mode, got[0], got[1], float(eps))


def _step_config(step: dict, file: str) -> dict:
    """A pipeline step's `config` mapping ({} when absent), its eps and observation keys checked."""
    config = step.get("config", {})
    if not isinstance(config, dict):
        raise LeRobotCheckpointError(f"{file}: step {step.get('registry_name')!r} has a config that "
                                     f"is not an object")
    eps = config.get("eps", 1e-8)
    if isinstance(eps, bool) or not isinstance(eps, (int, float)) or not 0 < eps <= MAX_EPS:
        raise LeRobotCheckpointError(f"{file}: eps must be a number in (0, {MAX_EPS:g}], got "
                                     f"{str(eps)[:40]!r}")
    keys = config.get("normalize_observation_keys")
    if keys is not None and not (isinstance(keys, list) and all(isinstance(k, str) for k in keys)):
        raise LeRobotCheckpointError(f"{file}: normalize_observation_keys must be a list of names")
    return config


def processor_state_file(folder: Path, file: str, registry: str) -> tuple:
    """(step config, statistics file path) of the one `registry` step of a pipeline JSON;
    refuses other steps, a non-empty rename map, a bad eps and a missing statistics file."""
    pipe = read_json(folder / file)
    steps = pipe.get("steps")
    if not isinstance(steps, list):
        raise LeRobotCheckpointError(f"{file}: no list of steps")
    found = None
    for step in steps:
        name = step.get("registry_name") if isinstance(step, dict) else None
        if name == registry and found is None:
            found = step
        elif name not in _PASSIVE_STEPS:
            raise LeRobotCheckpointError(f"{file}: processor step {name!r} is not supported")
        elif name == "rename_observations_processor" and _step_config(step, file).get("rename_map"):
            raise LeRobotCheckpointError(f"{file}: a non-empty rename_map is not supported")
    if found is None or not isinstance(found.get("state_file"), str):
        raise LeRobotCheckpointError(f"{file}: no {registry} step with a state_file")
    state = folder / Path(found["state_file"]).name
    if not state.is_file():
        raise LeRobotCheckpointError(f"{file}: statistics file {state.name} is missing")
    return _step_config(found, file), state


def _processor_step(folder: Path, file: str, registry: str) -> tuple:
    """(config, stats tensors, file name) of the one `registry` step of a pipeline JSON."""
    config, state = processor_state_file(folder, file, registry)
    return config, load_tensors(state), state.name


def statistics_files(folder: Path) -> list:
    """The statistics files read_statistics reads (in its order; none for the pre-0.4 layout,
    whose statistics live in model.safetensors), found from the pipeline JSONs alone."""
    if not (folder / PREPROCESSOR).is_file():
        return []
    files = []
    for pipe, registry in ((PREPROCESSOR, "normalizer_processor"),
                           (POSTPROCESSOR, "unnormalizer_processor")):
        files += [pipe, processor_state_file(folder, pipe, registry)[1].name]
    return files


def _norm_map(cfg: dict, where: str) -> dict:
    m = cfg.get("norm_map", cfg.get("normalization_mapping"))
    if not isinstance(m, dict):
        raise LeRobotCheckpointError(f"{where}: no normalization mapping")
    return m


def read_statistics(folder: Path, lr: dict, cams: Sequence[str], weights: Dict[str, torch.Tensor]):
    """(state FeatureNorm, {camera: FeatureNorm}, action FeatureNorm, layout, files read)."""
    image_shape = (3, 1, 1)
    legacy = {k: v for k, v in weights.items() if k.startswith(LEGACY_PREFIXES)}
    if (folder / PREPROCESSOR).is_file() or not legacy:
        if not (folder / PREPROCESSOR).is_file():
            raise LeRobotCheckpointError(f"{folder}: {PREPROCESSOR} is missing (and "
                                         "model.safetensors holds no normalization buffers)")
        if not (folder / POSTPROCESSOR).is_file():
            raise LeRobotCheckpointError(f"{folder}: {POSTPROCESSOR} is missing")
        pre_cfg, pre, pre_file = _processor_step(folder, PREPROCESSOR, "normalizer_processor")
        post_cfg, post, post_file = _processor_step(folder, POSTPROCESSOR, "unnormalizer_processor")
        pre_map, post_map = _norm_map(pre_cfg, PREPROCESSOR), _norm_map(post_cfg, POSTPROCESSOR)
        only = pre_cfg.get("normalize_observation_keys")
        eps_pre, eps_post = float(pre_cfg.get("eps", 1e-8)), float(post_cfg.get("eps", 1e-8))

        def mode(key, ftype, m):
            return "IDENTITY" if only is not None and key not in only else m.get(ftype, "IDENTITY")
        state = _feature_norm(STATE_KEY, mode(STATE_KEY, "STATE", pre_map), pre, (ROBOT_DIM,),
                              eps_pre, pre_file)
        images = {c: _feature_norm(IMAGE_PREFIX + c, mode(IMAGE_PREFIX + c, "VISUAL", pre_map),
                                   pre, image_shape, eps_pre, pre_file) for c in cams}
        action = _feature_norm(ACTION_KEY, post_map.get("ACTION", "IDENTITY"), post,
                               (ROBOT_DIM,), eps_post, post_file)
        return state, images, action, "processor", [PREPROCESSOR, pre_file, POSTPROCESSOR, post_file]
    # Before LeRobot 0.4: buffers inside the model, named buffer_<feature with _ for .>.
    modes = _norm_map(lr, CONFIG)

    def buffers(prefix, key):
        head = f"{prefix}buffer_{key.replace('.', '_')}."
        return {key + "." + k[len(head):]: v for k, v in legacy.items() if k.startswith(head)}
    state = _feature_norm(STATE_KEY, modes.get("STATE", "IDENTITY"),
                          buffers("normalize_inputs.", STATE_KEY), (ROBOT_DIM,), 1e-8, WEIGHTS)
    images = {c: _feature_norm(IMAGE_PREFIX + c, modes.get("VISUAL", "IDENTITY"),
                               buffers("normalize_inputs.", IMAGE_PREFIX + c), image_shape,
                               1e-8, WEIGHTS) for c in cams}
    action = _feature_norm(ACTION_KEY, modes.get("ACTION", "IDENTITY"),
                           buffers("unnormalize_outputs.", ACTION_KEY), (ROBOT_DIM,), 1e-8, WEIGHTS)
    return state, images, action, "legacy", []
