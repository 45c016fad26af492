"""Checkpoints without pickle: `<stem>.safetensors` (weights) + `<stem>.json` (sidecar).

The sidecar holds the format tag, the full PolicyConfig, the variant, normalization stats,
the parameter count and provenance (dataset hash, seed, step, losses, code revision).
A checkpoint's identity is sha256(bytes of <stem>.safetensors + bytes of <stem>.json).

Resumable training state lives beside the `last` checkpoint as `<stem>.state.safetensors`
(optimizer tensors, RNG states as uint8 tensors) + `<stem>.state.json` (scalars).
"""
from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass
from pathlib import Path

import torch
from safetensors import SafetensorError
from safetensors.torch import load_file, save_file

from act_sim_node.core.provenance import code_revision as _shared_code_revision

from .config import PolicyConfig, config_from_dict
from .model import ACT, count_parameters
from .normalization import NormStats

FORMAT = "act-policy-checkpoint/1"
STATE_FORMAT = "act-policy-train-state/1"


class CheckpointError(ValueError):
    """A checkpoint that cannot be used: missing, unreadable, or not matching its config."""


@dataclass
class LoadedCheckpoint:
    model: ACT
    config: PolicyConfig
    norm: NormStats
    meta: dict  # the whole sidecar
    sha256: str
    weights_path: Path


def checkpoint_paths(path) -> tuple[Path, Path]:
    """Accept `<stem>`, `<stem>.safetensors` or `<stem>.json` -> (weights, sidecar)."""
    p = Path(path)
    if p.is_dir():
        stems = sorted(q.stem for q in p.glob("*.safetensors") if not q.stem.endswith(".state"))
        raise CheckpointError(f"{p} is a directory; name a checkpoint in it, one of {stems}")
    name = p.name
    for suffix in (".safetensors", ".json"):
        if name.endswith(suffix):
            name = name[: -len(suffix)]
    stem = p.with_name(name)
    return stem.with_name(name + ".safetensors"), stem.with_name(name + ".json")


def _atomic_write(path: Path, write) -> None:
    tmp = path.with_name(path.name + ".tmp")
    write(tmp)
    os.replace(tmp, path)


def code_revision() -> str:
    """The harness checkout's git revision ("-dirty" if tracked files are modified, "unknown"
    outside a checkout): the one helper the demos and the runner use too."""
    return _shared_code_revision(mark_dirty=True)


def checkpoint_sha256(path) -> str:
    weights, sidecar = checkpoint_paths(path)
    h = hashlib.sha256()
    for p in (weights, sidecar):
        with open(p, "rb") as f:
            for block in iter(lambda: f.read(1 << 20), b""):
                h.update(block)
    return h.hexdigest()


def save_checkpoint(path, model: ACT, norm: NormStats, provenance: dict) -> Path:
    """Write weights + sidecar (each atomically). Returns the weights path."""
    weights, sidecar = checkpoint_paths(path)
    weights.parent.mkdir(parents=True, exist_ok=True)
    state = {k: v.detach().to("cpu").contiguous() for k, v in model.state_dict().items()}
    meta = {
        "format": FORMAT,
        "variant": model.cfg.variant,
        "config": model.cfg.to_dict(),
        "normalization": norm.to_dict(),
        "parameters": count_parameters(model),
        "provenance": provenance,
    }
    _atomic_write(weights, lambda p: save_file(state, str(p), metadata={"format": FORMAT}))
    _atomic_write(sidecar, lambda p: p.write_text(json.dumps(meta, indent=2, sort_keys=True)))
    return weights


def read_sidecar(path) -> dict:
    _, sidecar = checkpoint_paths(path)
    if not sidecar.is_file():
        raise CheckpointError(f"checkpoint sidecar not found: {sidecar}")
    try:
        meta = json.loads(sidecar.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise CheckpointError(f"{sidecar}: not valid JSON ({exc})") from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise CheckpointError(f"{sidecar}: not an act-policy checkpoint (format {FORMAT!r} expected)")
    return meta


def read_weights(weights: Path, device="cpu") -> dict:
    if not weights.is_file():
        raise CheckpointError(f"checkpoint weights not found: {weights}")
    try:
        return load_file(str(weights), device=str(device))
    except (SafetensorError, OSError, ValueError, RuntimeError) as exc:
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise CheckpointError(f"{weights}: not a readable safetensors file ({msg})") from None


def check_state_matches(model: torch.nn.Module, state: dict, where: str) -> None:
    """Raise CheckpointError naming the first key/shape mismatch between model and state."""
    want = model.state_dict()
    missing = sorted(set(want) - set(state))
    unexpected = sorted(set(state) - set(want))
    wrong = [k for k in want if k in state and tuple(state[k].shape) != tuple(want[k].shape)]
    if missing or unexpected or wrong:
        parts = []
        if wrong:
            k = wrong[0]
            parts.append(f"{len(wrong)} shape mismatch(es), e.g. {k}: checkpoint "
                         f"{tuple(state[k].shape)} vs config {tuple(want[k].shape)}")
        if missing:
            parts.append(f"{len(missing)} missing tensor(s), e.g. {missing[0]}")
        if unexpected:
            parts.append(f"{len(unexpected)} unexpected tensor(s), e.g. {unexpected[0]}")
        raise CheckpointError(f"{where}: weights do not match the config: " + "; ".join(parts))


def load_checkpoint(path, device="cpu") -> LoadedCheckpoint:
    """Load with safetensors only (no code execution); the model is returned in eval mode."""
    weights, sidecar = checkpoint_paths(path)
    meta = read_sidecar(path)
    try:
        cfg = config_from_dict(meta.get("config", {}))
        norm = NormStats.from_dict(meta.get("normalization", {}))
        norm.check_dims(cfg.state_dim, cfg.action_dim)
    except (ValueError, TypeError) as exc:
        raise CheckpointError(f"{sidecar}: {exc}") from None
    if meta.get("variant") != cfg.variant:
        raise CheckpointError(f"{sidecar}: variant {meta.get('variant')!r} disagrees with "
                              f"config variant {cfg.variant!r}")
    # Backbone weights come from the checkpoint, never from the original local file.
    model = ACT(cfg.replace(backbone_weights=None, backbone_norm=(
        "frozen" if cfg.frozen_backbone_norm else "batch")))
    model.cfg = cfg
    state = read_weights(weights)
    check_state_matches(model, state, str(weights))
    model.load_state_dict(state, strict=True)
    model.to(device).eval()
    return LoadedCheckpoint(model, cfg, norm, meta, checkpoint_sha256(path), weights)


STORAGE_DTYPES = {"float32": torch.float32, "bfloat16": torch.bfloat16,
                  "float16": torch.float16}


def export_checkpoint(src, dst, weights_dtype: str = "bfloat16",
                      reproduce: list[str] | None = None) -> Path:
    """Copy checkpoint `src` to `dst` for distribution, its float *parameters* stored as
    `weights_dtype` (buffers such as BatchNorm statistics keep their dtype; loading casts back
    to float32). The sidecar keeps the source's config, normalization and provenance and adds
    an `export` block: source path and sha256, storage dtype and the commands that reproduce
    the source (`reproduce`). Refuses to overwrite an existing `dst`."""
    if weights_dtype not in STORAGE_DTYPES:
        raise CheckpointError(f"weights dtype {weights_dtype!r} not one of {sorted(STORAGE_DTYPES)}")
    loaded = load_checkpoint(src)
    weights, sidecar = checkpoint_paths(dst)
    for p in (weights, sidecar):
        if p.exists():
            raise CheckpointError(f"{p} already exists; export to a new name")
    params = {name for name, _ in loaded.model.named_parameters()}
    dtype = STORAGE_DTYPES[weights_dtype]
    state = {k: (v.to(dtype) if k in params and v.is_floating_point() else v).contiguous()
             for k, v in read_weights(loaded.weights_path).items()}
    meta = dict(loaded.meta)
    meta["export"] = {"source": str(src), "source_sha256": loaded.sha256,
                      "weights_dtype": weights_dtype, "reproduce": list(reproduce or [])}
    weights.parent.mkdir(parents=True, exist_ok=True)
    _atomic_write(weights, lambda p: save_file(state, str(p), metadata={"format": FORMAT}))
    _atomic_write(sidecar, lambda p: p.write_text(json.dumps(meta, indent=2, sort_keys=True)))
    return weights


# ----------------------------------------------------------------------------- train state
def save_train_state(path, optimizer: torch.optim.Optimizer, scalars: dict,
                     rng: dict[str, torch.Tensor]) -> None:
    """Optimizer state + RNG states (uint8 tensors) + JSON scalars, without pickle."""
    stem = checkpoint_paths(path)[0].with_suffix("")
    tensors, per_param = {}, {}
    sd = optimizer.state_dict()
    for idx, st in sd["state"].items():
        for key, val in st.items():
            if isinstance(val, torch.Tensor):
                tensors[f"optim.{idx}.{key}"] = val.detach().to("cpu").contiguous()
            else:
                per_param.setdefault(str(idx), {})[key] = val
    for name, t in rng.items():
        tensors[f"rng.{name}"] = t.to("cpu").contiguous()
    groups = [{k: (list(v) if isinstance(v, tuple) else v) for k, v in g.items()}
              for g in sd["param_groups"]]
    meta = {"format": STATE_FORMAT, "scalars": scalars, "param_groups": groups,
            "param_state_scalars": per_param}
    st_path = stem.with_name(stem.name + ".state.safetensors")
    js_path = stem.with_name(stem.name + ".state.json")
    _atomic_write(st_path, lambda p: save_file(tensors, str(p)))
    _atomic_write(js_path, lambda p: p.write_text(json.dumps(meta, indent=2, sort_keys=True)))


def train_state_exists(path) -> bool:
    stem = checkpoint_paths(path)[0].with_suffix("")
    return (stem.with_name(stem.name + ".state.safetensors").is_file()
            and stem.with_name(stem.name + ".state.json").is_file())


def load_train_state(path, optimizer: torch.optim.Optimizer) -> tuple[dict, dict]:
    """Restore the optimizer in place; return (scalars, rng tensors by name)."""
    stem = checkpoint_paths(path)[0].with_suffix("")
    js_path = stem.with_name(stem.name + ".state.json")
    try:
        meta = json.loads(js_path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise CheckpointError(f"{js_path}: unreadable train state ({exc})") from None
    if meta.get("format") != STATE_FORMAT:
        raise CheckpointError(f"{js_path}: not an act-policy train state")
    tensors = read_weights(stem.with_name(stem.name + ".state.safetensors"))
    state: dict = {}
    for name, t in tensors.items():
        kind, _, rest = name.partition(".")
        if kind == "optim":
            idx, _, key = rest.partition(".")
            state.setdefault(int(idx), {})[key] = t
    for idx, extra in meta.get("param_state_scalars", {}).items():
        state.setdefault(int(idx), {}).update(extra)
    groups = []
    for g in meta["param_groups"]:
        g = dict(g)
        if "betas" in g:
            g["betas"] = tuple(g["betas"])
        groups.append(g)
    try:
        optimizer.load_state_dict({"state": state, "param_groups": groups})
    except (ValueError, KeyError, RuntimeError) as exc:
        raise CheckpointError(f"{js_path}: optimizer state does not match ({exc})") from None
    rng = {name[4:]: t for name, t in tensors.items() if name.startswith("rng.")}
    return meta["scalars"], rng
