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
from safetensors import SafetensorError, safe_open
from safetensors.torch import load_file, save_file

from act_sim_node.core import safe_files
from act_sim_node.core.provenance import code_revision as _shared_code_revision
from act_sim_node.core.staging import process_umask

from .config import PolicyConfig, config_from_dict
from .errors import CheckpointError
from .lerobot_checkpoint import lerobot_checkpoint_sha256
from .model import ACT, count_parameters
from .normalization import NormStats

FORMAT = "act-policy-checkpoint/1"
STATE_FORMAT = "act-policy-train-state/1"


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
    """Write through `<path>.tmp` and rename, so a crash never leaves a half file at `path`.
    The file gets the mode any new file gets under the process umask (0644 under 0022):
    safetensors' writer creates 0600 files, which other users of a shared zoo could not read."""
    tmp = path.with_name(path.name + ".tmp")
    write(tmp)
    os.chmod(tmp, 0o666 & ~process_umask())
    os.replace(tmp, path)


def code_revision() -> str:
    """The harness checkout's git revision ("-dirty" if tracked files are modified, "unknown"
    outside a checkout): the one helper the demos and the runner use too."""
    return _shared_code_revision(mark_dirty=True)


def _sha256_of(*paths: Path) -> str:
    h = hashlib.sha256()
    for p in paths:
        with open(p, "rb") as f:
            for block in iter(lambda: f.read(1 << 20), b""):
                h.update(block)
    return h.hexdigest()


def checkpoint_sha256(path) -> str:
    """The checkpoint's identity: sha256 over the bytes of <stem>.safetensors + <stem>.json.
    A folder is a LeRobot pretrained_model: its identity as lerobot_checkpoint computes it."""
    if Path(path).is_dir():
        return lerobot_checkpoint_sha256(path)
    return _sha256_of(*checkpoint_paths(path))


def save_checkpoint(path, model: ACT, norm: NormStats, provenance: dict,
                    record_weights_sha256: bool = False) -> Path:
    """Write weights + sidecar (each atomically). Returns the weights path.

    With `record_weights_sha256` the sidecar's provenance also gets `weights_sha256`, the
    sha256 of the weights file just written (the trainer's `last`, checked on resume)."""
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
    if record_weights_sha256:
        meta["provenance"] = {**provenance, "weights_sha256": _sha256_of(weights)}
    _atomic_write(sidecar, lambda p: p.write_text(json.dumps(meta, indent=2, sort_keys=True)))
    return weights


def read_sidecar(path) -> dict:
    _, sidecar = checkpoint_paths(path)
    if not sidecar.is_file():
        raise CheckpointError(f"checkpoint sidecar not found: {sidecar}")
    meta = safe_files.read_json(sidecar, CheckpointError)   # size and nesting bounded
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


def _mismatch(want: dict, got: dict, where: str) -> None:
    """Raise CheckpointError naming the first name/shape mismatch of two {name: shape} maps."""
    missing = sorted(set(want) - set(got))
    unexpected = sorted(set(got) - set(want))
    wrong = [k for k in want if k in got and tuple(got[k]) != tuple(want[k])]
    if missing or unexpected or wrong:
        parts = []
        if wrong:
            k = wrong[0]
            parts.append(f"{len(wrong)} shape mismatch(es), e.g. {k}: checkpoint "
                         f"{tuple(got[k])} vs config {tuple(want[k])}")
        if missing:
            parts.append(f"{len(missing)} missing tensor(s), e.g. {missing[0]}")
        if unexpected:
            parts.append(f"{len(unexpected)} unexpected tensor(s), e.g. {unexpected[0]}")
        raise CheckpointError(f"{where}: weights do not match the config: " + "; ".join(parts))


def check_state_matches(model: torch.nn.Module, state: dict, where: str) -> None:
    """Raise CheckpointError naming the first key/shape mismatch between model and state."""
    _mismatch({k: tuple(v.shape) for k, v in model.state_dict().items()},
              {k: tuple(v.shape) for k, v in state.items()}, where)


#: safetensors dtype names of the torch dtypes a checkpoint may hold.
_ST_DTYPE = {torch.float32: "F32", torch.bfloat16: "BF16", torch.float16: "F16",
             torch.int64: "I64"}


def read_header(weights: Path) -> dict:
    """{tensor name: (shape tuple, safetensors dtype name)} from the file's header only: no
    tensor is read or allocated (safetensors' own `safe_open`, which also refuses non-safetensors
    bytes such as a pickle without executing them)."""
    if not weights.is_file():
        raise CheckpointError(f"checkpoint weights not found: {weights}")
    try:
        with safe_open(str(weights), framework="pt") as f:
            out = {}
            for k in f.keys():
                sl = f.get_slice(k)
                out[k] = (tuple(sl.get_shape()), str(sl.get_dtype()))
            return out
    except (SafetensorError, OSError, ValueError, RuntimeError) as exc:
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise CheckpointError(f"{weights}: not a readable safetensors file ({msg})") from None


def check_header_matches(cfg: PolicyConfig, header: dict, where: str) -> None:
    """Compare the config's model with a weights header BEFORE the model is built.

    The model is laid out on PyTorch's `meta` device (shapes and dtypes, no storage), so a
    sidecar declaring a huge model costs nothing; layer counts beyond the number of stored
    tensors are refused before even that. Names and shapes must be equal; parameters may be
    stored as float32/bfloat16/float16 (exports), buffers exactly in their own dtype.
    Raises CheckpointError in one line naming the first offending tensor.
    """
    layers = cfg.enc_layers + cfg.dec_layers + cfg.vae_enc_layers
    if layers > len(header):
        raise CheckpointError(f"{where}: weights do not match the config: it declares {layers} "
                              f"transformer layers, the file holds only {len(header)} tensors")
    with torch.device("meta"):
        skeleton = ACT(cfg)
    want = skeleton.state_dict()
    _mismatch({k: tuple(v.shape) for k, v in want.items()},
              {k: shape for k, (shape, _) in header.items()}, where)
    params = {name for name, _ in skeleton.named_parameters()}
    for k, v in want.items():
        allowed = (("F32", "BF16", "F16") if k in params and v.is_floating_point()
                   else (_ST_DTYPE.get(v.dtype, str(v.dtype)),))
        if header[k][1] not in allowed:
            raise CheckpointError(f"{where}: weights do not match the config: {k} is stored as "
                                  f"{header[k][1]}, expected {' or '.join(allowed)}")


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
    build_cfg = cfg.replace(backbone_weights=None, backbone_norm=(
        "frozen" if cfg.frozen_backbone_norm else "batch"))
    check_header_matches(build_cfg, read_header(weights), str(weights))  # before allocating
    model = ACT(build_cfg)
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
def _state_paths(path) -> tuple[Path, Path]:
    """(<stem>.state.safetensors, <stem>.state.json) of checkpoint `path`."""
    stem = checkpoint_paths(path)[0].with_suffix("")
    return (stem.with_name(stem.name + ".state.safetensors"),
            stem.with_name(stem.name + ".state.json"))


def save_train_state(path, optimizer: torch.optim.Optimizer, scalars: dict,
                     rng: dict[str, torch.Tensor]) -> None:
    """Optimizer state + RNG states (uint8 tensors) + JSON scalars, without pickle.

    Written after the checkpoint `path` itself: both files record `scalars["step"]` and the
    sha256 of `<stem>.safetensors` (`weights_sha256`; in the tensor file's metadata), so
    `verify_train_state` can tell that weights, sidecar and optimizer state are of one step."""
    weights_sha256 = _sha256_of(checkpoint_paths(path)[0])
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
            "param_state_scalars": per_param, "weights_sha256": weights_sha256}
    st_path, js_path = _state_paths(path)
    tag = {"format": STATE_FORMAT, "step": str(int(scalars["step"])), "weights_sha256": weights_sha256}
    _atomic_write(st_path, lambda p: save_file(tensors, str(p), metadata=tag))
    _atomic_write(js_path, lambda p: p.write_text(json.dumps(meta, indent=2, sort_keys=True)))


def train_state_exists(path) -> bool:
    stem = checkpoint_paths(path)[0].with_suffix("")
    return (stem.with_name(stem.name + ".state.safetensors").is_file()
            and stem.with_name(stem.name + ".state.json").is_file())


def load_train_state(path, optimizer: torch.optim.Optimizer) -> tuple[dict, dict]:
    """Restore the optimizer in place; return (scalars, rng tensors by name)."""
    st_path, js_path = _state_paths(path)
    meta = safe_files.read_json(js_path, CheckpointError)
    if not isinstance(meta, dict) or meta.get("format") != STATE_FORMAT:
        raise CheckpointError(f"{js_path}: not an act-policy train state")
    tensors = read_weights(st_path)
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


def verify_train_state(path) -> int:
    """Check that checkpoint `path` (weights + sidecar) and its resume state (`.state.json`,
    `.state.safetensors`) belong to one training step; return that step.

    Each of the three records a step and the weights' sha256 (`weights_sha256`); all must
    equal each other and the sha256 of the weights file on disk. A torn set - e.g. weights
    of one step beside the sidecar or optimizer state of another, left by a crash between
    writes or by copying files - raises CheckpointError in one line. Resume states written
    before these records existed (no hash anywhere) are accepted when their steps agree.
    """
    weights, _ = checkpoint_paths(path)
    st_path, js_path = _state_paths(path)
    prov = read_sidecar(path).get("provenance")
    meta = safe_files.read_json(js_path, CheckpointError)
    if not isinstance(meta, dict):
        raise CheckpointError(f"{js_path}: not an act-policy train state (not a JSON object)")
    try:
        with safe_open(str(st_path), framework="pt") as f:
            tag = f.metadata() or {}
    except (OSError, json.JSONDecodeError, UnicodeDecodeError, SafetensorError) as exc:
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise CheckpointError(f"{st_path.parent / st_path.stem}: unreadable train state ({msg})") from None
    if not isinstance(prov, dict) or not isinstance(meta, dict) or not isinstance(meta.get("scalars"), dict):
        raise CheckpointError(f"{js_path}: malformed train state or sidecar provenance")

    def as_step(v):
        try:
            return int(v)
        except (TypeError, ValueError):
            return None

    records = {"sidecar": (as_step(prov.get("step")), prov.get("weights_sha256")),
               "state.json": (as_step(meta["scalars"].get("step")), meta.get("weights_sha256")),
               "state.safetensors": (as_step(tag.get("step")), tag.get("weights_sha256"))}
    hashes = {k: h for k, (_, h) in records.items()}
    if all(h is None for h in hashes.values()):  # written before these records existed
        steps = {records["sidecar"][0], records["state.json"][0]}
        if len(steps) == 1 and None not in steps:
            return steps.pop()
    actual = _sha256_of(weights)
    steps = {k: s for k, (s, _) in records.items()}
    if len(set(steps.values())) != 1 or None in steps.values() or any(h != actual for h in hashes.values()):
        shown = "; ".join(f"{k} step {s} weights {str(hashes[k])[:12]}" for k, s in steps.items())
        raise CheckpointError(f"{weights.parent / weights.stem}: torn resume state, its files are "
                              f"not of one step (weights file {actual[:12]}; {shown}); restore a "
                              f"matching set or use a new --out directory")
    return steps["sidecar"]
