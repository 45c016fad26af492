"""The random LeRobot ACTs the LeRobot tests use, made in ONE LeRobot interpreter per session.

Starting LeRobot's Python (torch + lerobot imports) is the expensive part of these tests, so
root conftest.py's session fixture `lerobot_reference_run` calls `make_reference(root)` once:
it writes every equivalence case's observations (.npy, no pickle), runs lerobot_reference.py
over all cases plus the node test's build-only checkpoint, and returns their folders. Imports
only the standard library and numpy (no harness, no torch).
"""
import json
import os
import subprocess
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
STEPS = 20
H, W = 64, 96  # a 2x3 backbone feature map: rows and columns cannot be confused
SMALL = {"state_dim": 14, "action_dim": 14, "image_hw": [H, W], "chunk_size": 8,
         "dim_model": 32, "n_heads": 2, "dim_feedforward": 64, "n_encoder_layers": 2,
         "n_decoder_layers": 1, "n_vae_encoder_layers": 1, "latent_dim": 4}
CASES = {
    "chunked_vae": dict(use_vae=True, n_action_steps=5, cameras=["top"], seed=0),
    "chunked_no_vae": dict(use_vae=False, n_action_steps=8, cameras=["top"], seed=1),
    "ensemble_vae": dict(use_vae=True, n_action_steps=1, temporal_ensemble_coeff=0.01,
                         cameras=["top"], seed=2),
    "ensemble_no_vae": dict(use_vae=False, n_action_steps=1, temporal_ensemble_coeff=-0.5,
                            cameras=["top"], seed=3),
    "two_cameras": dict(use_vae=True, n_action_steps=3, cameras=["top", "left_wrist"], seed=4,
                        n_decoder_layers=2),
}
# tests/test_lerobot_node.py: a checkpoint only (top camera, NODE_HW), served by the real node
NODE_HW = (48, 64)
NODE_CASE = {"name": "node_processor", "state_dim": 14, "action_dim": 14,
             "image_hw": list(NODE_HW), "chunk_size": 8, "n_action_steps": 8, "dim_model": 32,
             "n_heads": 2, "dim_feedforward": 64, "n_encoder_layers": 1, "n_decoder_layers": 1,
             "n_vae_encoder_layers": 1, "latent_dim": 4, "use_vae": True, "cameras": ["top"],
             "seed": 7}


def config_json_edit(**changes):
    """A folder edit for the refusal tests: set config.json values, a key "a/b/c" reaching
    into nested mappings (e.g. "input_features/observation.state/shape")."""
    def edit(d):
        cfg = json.loads((d / "config.json").read_text())
        for key, value in changes.items():
            target = cfg
            *path, last = key.split("/")
            for p in path:
                target = target[p]
            target[last] = value
        (d / "config.json").write_text(json.dumps(cfg))
    return edit


def lerobot_env(tmp: Path) -> dict:
    """The environment for LeRobot's Python: none of ours, Hugging Face offline, in `tmp`."""
    env = {k: v for k, v in os.environ.items()
           if k not in ("PYTHONPATH", "PYTHONHOME", "VIRTUAL_ENV", "AMENT_PREFIX_PATH")}
    env.update(HF_HUB_OFFLINE="1", HF_HOME=str(tmp / "hf"), HF_LEROBOT_HOME=str(tmp / "hf_lr"))
    return env


def observations(folder: Path, cameras, seed):
    """Fixed observations: qpos near the stats' scale, uint8 frames; saved without pickle."""
    rng = np.random.default_rng(100 + seed)
    folder.mkdir(parents=True)
    qpos = rng.standard_normal((STEPS, 14)) * 0.5
    np.save(folder / "qpos.npy", qpos, allow_pickle=False)
    images = {}
    for c in cameras:
        images[c] = rng.integers(0, 256, (STEPS, H, W, 3), dtype=np.uint8)
        np.save(folder / f"images_{c}.npy", images[c], allow_pickle=False)
    return qpos, images


def make_reference(python: str, root: Path) -> dict:
    """One LeRobot run over every case. Returns {"cases": {name: (checkpoint folder, qpos,
    images, LeRobot's actions (STEPS, 14), LeRobot's first chunk (chunk, 14))},
    "node_checkpoint": the node case's folder, "versions": LeRobot's JSON line}."""
    cases, obs = [], {}
    for name, extra in CASES.items():
        case = {**SMALL, **extra, "name": name, "checkpoint_dir": str(root / name / "ckpt"),
                "inputs_dir": str(root / name / "inputs"), "out_dir": str(root / name / "out")}
        obs[name] = observations(Path(case["inputs_dir"]), case["cameras"], case["seed"])
        cases.append(case)
    cases.append({**NODE_CASE, "checkpoint_dir": str(root / NODE_CASE["name"])})
    spec = root / "spec.json"
    spec.write_text(json.dumps({"cases": cases, "threads": 2}))
    proc = subprocess.run([python, str(HERE / "lerobot_reference.py"), str(spec)],
                          capture_output=True, text=True, env=lerobot_env(root), timeout=1200)
    assert proc.returncode == 0, proc.stderr[-3000:]
    out = {}
    for case in cases[:-1]:
        res = Path(case["out_dir"])
        out[case["name"]] = (Path(case["checkpoint_dir"]), *obs[case["name"]],
                             np.load(res / "actions.npy", allow_pickle=False),
                             np.load(res / "chunk0.npy", allow_pickle=False))
    return {"cases": out, "node_checkpoint": root / NODE_CASE["name"],
            "versions": proc.stdout.strip().splitlines()[-1]}
