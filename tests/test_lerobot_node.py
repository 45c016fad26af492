"""LeRobot checkpoints through the harness, real processes: a tiny random LeRobot ACT made and
saved by LeRobot itself (ACT_LEROBOT_PYTHON; src/act_policy_node/test/lerobot_cases.py, made in the
session's one LeRobot run),
in both of LeRobot's layouts (processor files; pre-0.4 statistics inside model.safetensors),
is an `act` arm of an experiment: `act-eval run` serves it with `ros2 run act_policy_node
policy -p checkpoint:=<folder>`, the episodes record its identity, and `audit --repolicy`
re-runs it and passes. Folders for another robot, policy or with broken statistics are refused
by the node's loader in one line; a real node start on one of them exits 2 with that line."""
import argparse
import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from safetensors.torch import load_file, save_file

from act_eval_orchestrator import cli
from act_eval_orchestrator.core.audit import audit_experiment
from act_eval_orchestrator.runner import run_main
from act_policy_node.core.checkpoint import CheckpointError, checkpoint_sha256
from act_policy_node.core.policy_loader import load_policy
from nodeproc import ROOT

LEROBOT_PYTHON = os.environ.get("ACT_LEROBOT_PYTHON", "")
HAVE_LEROBOT = bool(LEROBOT_PYTHON and Path(LEROBOT_PYTHON).is_file())
sys.path.insert(0, str(ROOT / "src/act_policy_node/test"))
from lerobot_cases import NODE_HW, config_json_edit  # noqa: E402

(H, W), STEPS = NODE_HW, 12
pytestmark = pytest.mark.skipif(
    not HAVE_LEROBOT and os.environ.get("ACT_REQUIRE_LEROBOT") != "1",
    reason="ACT_LEROBOT_PYTHON does not name LeRobot's Python (scripts/setup_lerobot_env.sh)")


def legacy_copy(src: Path, dst: Path) -> Path:
    """The same checkpoint in LeRobot's pre-0.4 layout (statistics as buffers in the weights)."""
    dst.mkdir()
    shutil.copy(src / "config.json", dst / "config.json")
    weights = load_file(str(src / "model.safetensors"))
    pre = load_file(str(next(src.glob("policy_preprocessor_step_*_normalizer_processor.safetensors"))))
    post = load_file(str(next(src.glob("policy_postprocessor_step_*.safetensors"))))
    for key, value in pre.items():
        feature, stat = key.rsplit(".", 1)
        if stat in ("mean", "std"):
            weights[f"normalize_inputs.buffer_{feature.replace('.', '_')}.{stat}"] = value
    for stat in ("mean", "std"):
        weights[f"unnormalize_outputs.buffer_action.{stat}"] = post[f"action.{stat}"]
    save_file(weights, str(dst / "model.safetensors"))
    return dst


@pytest.fixture(scope="module")
def checkpoints(lerobot_reference_run, tmp_path_factory):
    """The node case of the session's one LeRobot run (root conftest.py), and its legacy copy."""
    processor = lerobot_reference_run["node_checkpoint"]
    return {"processor": processor,
            "legacy": legacy_copy(processor, tmp_path_factory.mktemp("lerobot_legacy") / "legacy")}


def test_lerobot_arms_run_record_and_pass_the_audit_with_repolicy(checkpoints, tmp_path, capsys):
    (tmp_path / "sim.yaml").write_text(f"cameras: [top]\nimage_height_px: {H}\n"
                                       f"image_width_px: {W}\n")
    exp = {"name": "lr", "task": "transfer_cube",
           "pose_suite": str(ROOT / "config/poses/transfer_cube_50.yaml"), "pose_indices": [0],
           "episode_length_steps": STEPS, "sim_config": str(tmp_path / "sim.yaml"),
           "record_images": "all", "compare": ["lerobot_chunked", "lerobot_legacy_ensemble"],
           "arms": [{"name": "lerobot_chunked", "policy": "act", "execution": "chunked",
                     "n_action_steps": 3, "checkpoints": {0: str(checkpoints["processor"])}},
                    {"name": "lerobot_legacy_ensemble", "policy": "act",
                     "execution": "temporal_ensemble",
                     "checkpoints": {0: str(checkpoints["legacy"])}}]}
    (tmp_path / "exp.yaml").write_text(json.dumps(exp))
    assert run_main(argparse.Namespace(config=str(tmp_path / "exp.yaml"), bags=str(tmp_path / "bags"),
                                       set=[], attach=False, arm=None, seed=None, quiet=True,
                                       no_report=True)) == 0
    for arm, layout in (("lerobot_chunked", "processor"), ("lerobot_legacy_ensemble", "legacy")):
        episode = json.loads(next((tmp_path / "bags/lr" / arm).glob("seed0/pose*/episode.json"))
                             .read_text())
        policy = load_policy(checkpoints[layout])
        assert policy.checkpoint.layout == layout
        assert episode["checkpoint_sha256"] == policy.sha256 == checkpoint_sha256(checkpoints[layout])
    report = audit_experiment(tmp_path / "bags/lr", repolicy=True)
    assert report.problems == [] and report.summary["repolicy_checked"] == 2, report.summary
    assert cli.main(["audit", "--repolicy", str(tmp_path / "bags/lr")]) == 0
    assert "PASS: 2 of 2 bag(s) pass" in capsys.readouterr().out


def _rename_camera(d):
    cfg = json.loads((d / "config.json").read_text())
    cfg["input_features"]["observation.images.cam_high"] = cfg["input_features"].pop(
        "observation.images.top")
    (d / "config.json").write_text(json.dumps(cfg))


def _nan_state_std(d):
    f = next(d.glob("policy_preprocessor_step_*_normalizer_processor.safetensors"))
    stats = load_file(str(f))
    stats["observation.state.std"] = torch.full_like(stats["observation.state.std"], float("nan"))
    save_file(stats, str(f))


BAD_FOLDERS = {  # name: (edit, the one line's message)
    "state_dim": (config_json_edit(**{"input_features/observation.state/shape": [6]}),
                  "observation.state shape \\[6\\]"),
    "camera": (_rename_camera, "needs camera\\(s\\) \\['cam_high'\\]"),
    "diffusion": (config_json_edit(type="diffusion"), "policy type 'diffusion' is not supported"),
    "no_postprocessor": (lambda d: (d / "policy_postprocessor.json").unlink(),
                         "policy_postprocessor.json is missing"),
    "nan_stats": (_nan_state_std, "observation.state.std is not finite"),
    "shapes": (config_json_edit(dim_feedforward=128), "has shape"),
}


def _bad_copy(checkpoints, tmp_path, name):
    folder = tmp_path / name
    shutil.copytree(checkpoints["processor"], folder)
    BAD_FOLDERS[name][0](folder)
    return folder


@pytest.mark.parametrize("name", sorted(set(BAD_FOLDERS) - {"camera"}))
def test_a_bad_lerobot_folder_is_refused_by_the_nodes_loader_in_one_line(checkpoints, tmp_path, name):
    """The loader the node starts with (load_policy, the stock scenes' cameras), in-process: the
    node turns exactly this error into its one line and exit 2 (the node start below checks
    that path once; a node start per folder costs a torch import each)."""
    folder = _bad_copy(checkpoints, tmp_path, name)
    before = sorted(p.name for p in folder.iterdir())
    with pytest.raises(CheckpointError) as info:
        load_policy(folder)
    assert "\n" not in str(info.value) and re.search(BAD_FOLDERS[name][1], str(info.value))
    assert sorted(p.name for p in folder.iterdir()) == before  # nothing written


def test_a_bad_lerobot_folder_stops_the_node_with_one_line(checkpoints, tmp_path):
    """A real node start (ros2 run) on a folder needing a camera our scenes lack: exit 2, one line."""
    folder = _bad_copy(checkpoints, tmp_path, "camera")
    before = sorted(p.name for p in folder.iterdir())
    proc = subprocess.run([sys.executable, str(ROOT / "scripts/bin/ros2"), "run", "act_policy_node",
                           "policy", "--ros-args", "-p", f"checkpoint:={folder}"],
                          capture_output=True, text=True, timeout=300)
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert len(lines) == 1 and lines[0].startswith("policy: error: "), proc.stderr
    assert re.search(BAD_FOLDERS["camera"][1], lines[0]), lines[0]
    assert sorted(p.name for p in folder.iterdir()) == before  # nothing written
