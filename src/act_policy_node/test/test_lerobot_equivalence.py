"""LeRobot ACT checkpoints through our loader give LeRobot's own actions (<= 1e-5).

LeRobot itself runs in its own Python (the environment variable ACT_LEROBOT_PYTHON names its
interpreter; the project's set-up provides it): `lerobot_reference.py` builds small random
LeRobot ACTs with LeRobot's classes, saves them with LeRobot's save_pretrained and processor
pipelines, and runs LeRobot's select_action on observations written here. Our
LeRobotActPolicy then loads the same folders (no LeRobot import) and must produce the same
actions: chunked (n_action_steps below and equal to the chunk), temporal ensembling (LeRobot's
ensembler, positive and negative coefficient), with and without the VAE encoder, two cameras,
and the pre-0.4 layout with the statistics inside model.safetensors. The cases
(lerobot_cases.py) are made in one LeRobot run per session (root conftest.py). The refusals (one line)
are checked on copies of those folders; the config-only refusals need no LeRobot.
"""
import json
import os
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from safetensors.torch import load_file, save_file

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
import policy_test_utils  # noqa: E402,F401  (puts the package on sys.path, 1 thread)

from act_policy_node.core.execution import ExecutionConfig  # noqa: E402
from act_policy_node.core.lerobot_checkpoint import (  # noqa: E402
    LeRobotCheckpointError, is_lerobot_checkpoint, load_lerobot_checkpoint)
from act_policy_node.core.lerobot_policy import LeRobotActPolicy  # noqa: E402
from act_policy_node.core.served_policy import has_cxx_compiler  # noqa: E402

from lerobot_cases import CASES, STEPS, config_json_edit  # noqa: E402

LEROBOT_PYTHON = os.environ.get("ACT_LEROBOT_PYTHON", "")
TOL = 1e-5
HAVE_LEROBOT = bool(LEROBOT_PYTHON and Path(LEROBOT_PYTHON).is_file())
# run_tests.sh (make test) sets ACT_REQUIRE_LEROBOT=1: there a missing LeRobot is a failure.
REQUIRE_LEROBOT = os.environ.get("ACT_REQUIRE_LEROBOT") == "1"
needs_lerobot = pytest.mark.skipif(
    not HAVE_LEROBOT and not REQUIRE_LEROBOT,
    reason="ACT_LEROBOT_PYTHON does not name a Python with lerobot installed (the set-up's "
           "pinned LeRobot environment); the equivalence tests need LeRobot itself")


@pytest.fixture(scope="module")
def reference(lerobot_reference_run):
    """LeRobot's run over every case (once per session, root conftest.py):
    {name: (folder, qpos, images, actions, chunk0)}."""
    print(lerobot_reference_run["versions"])
    return lerobot_reference_run["cases"]


def _rollout(policy, qpos, images):
    policy.reset()
    return np.stack([policy.act(qpos[t], {c: v[t] for c, v in images.items()})
                     for t in range(len(qpos))])


@needs_lerobot
@pytest.mark.parametrize("name", list(CASES))
def test_actions_match_lerobot_select_action(reference, name):
    folder, qpos, images, want, chunk0 = reference[name]
    policy = LeRobotActPolicy(folder)
    coeff = CASES[name].get("temporal_ensemble_coeff")
    assert policy.execution == ("temporal_ensemble" if coeff is not None else "chunked")
    first = policy.predict_chunk(qpos[0], {c: v[0] for c, v in images.items()})
    got = _rollout(policy, qpos, images)
    chunk_diff, diff = np.abs(first - chunk0).max(), np.abs(got - want).max()
    print(f"{name}: max |diff| chunk {chunk_diff:.2e}, actions {diff:.2e}, "
          f"queries {policy.queries}")
    assert got.shape == want.shape == (STEPS, 14)
    assert chunk_diff <= TOL and diff <= TOL
    n = 1 if coeff is not None else CASES[name]["n_action_steps"]
    assert policy.queries == -(-STEPS // n)


@needs_lerobot
@pytest.mark.skipif(not has_cxx_compiler(),
                    reason="torch_compile needs a C++ compiler on PATH (the machines here have g++)")
def test_a_lerobot_checkpoint_compiled_still_matches_lerobot(reference):
    """torch_compile inductor_frozen on a LeRobot checkpoint (the same compile_model as ours):
    still within TOL of LeRobot's select_action, chunked, and repeatable."""
    name = next(n for n, case in CASES.items() if case.get("temporal_ensemble_coeff") is None)
    folder, qpos, images, want, _ = reference[name]
    policy = LeRobotActPolicy(folder)
    policy.compile_model("inductor_frozen")
    got = _rollout(policy, qpos, images)
    print(f"{name} compiled: max |diff| actions {np.abs(got - want).max():.2e}")
    assert np.abs(got - want).max() <= TOL
    np.testing.assert_array_equal(_rollout(policy, qpos, images), got)


def _legacy_copy(src: Path, dst: Path) -> Path:
    """The same checkpoint in LeRobot's pre-0.4 layout: stats as buffers in the weights."""
    dst.mkdir()
    shutil.copy(src / "config.json", dst / "config.json")
    weights = load_file(str(src / "model.safetensors"))
    pre = load_file(str(next(src.glob("policy_preprocessor_step_*_normalizer_processor.safetensors"))))
    post = load_file(str(next(src.glob("policy_postprocessor_step_*.safetensors"))))
    for key, value in pre.items():
        feature, stat = key.rsplit(".", 1)
        if stat in ("mean", "std"):
            prefix = "normalize_targets" if feature == "action" else "normalize_inputs"
            weights[f"{prefix}.buffer_{feature.replace('.', '_')}.{stat}"] = value
    for stat in ("mean", "std"):
        weights[f"unnormalize_outputs.buffer_action.{stat}"] = post[f"action.{stat}"]
    save_file(weights, str(dst / "model.safetensors"))
    return dst


@needs_lerobot
def test_legacy_layout_matches(reference, tmp_path):
    folder, qpos, images, want, _ = reference["ensemble_vae"]
    legacy = LeRobotActPolicy(_legacy_copy(folder, tmp_path / "legacy"))
    assert legacy.checkpoint.layout == "legacy"
    assert np.abs(_rollout(legacy, qpos, images) - want).max() <= TOL


@needs_lerobot
def test_execution_override_and_frame_checks(reference):
    folder, qpos, images, want, chunk0 = reference["chunked_vae"]
    policy = LeRobotActPolicy(folder, execution=ExecutionConfig("chunked", n_action_steps=8))
    got = _rollout(policy, qpos[:8], images)
    assert np.abs(got - chunk0).max() <= TOL  # the whole first chunk, open loop
    with pytest.raises(ValueError, match="takes"):
        policy.predict_chunk(qpos[0], {"top": images["top"][0][:32]})
    with pytest.raises(ValueError, match="lacks camera"):
        policy.predict_chunk(qpos[0], {"front": images["top"][0]})
    with pytest.raises(LeRobotCheckpointError, match="needs camera"):
        load_lerobot_checkpoint(folder, cameras=["front"])


def _broken(src: Path, dst: Path, edit):
    shutil.copytree(src, dst)
    edit(dst)
    return dst


def _stat_edit(key, value):
    def edit(d):
        f = next(d.glob("policy_preprocessor_step_*_normalizer_processor.safetensors"))
        stats = load_file(str(f))
        stats[key] = torch.full_like(stats[key], value)
        save_file(stats, str(f))
    return edit


def _weights_edit(d):
    w = load_file(str(d / "model.safetensors"))
    w["model.action_head.weight"] = torch.zeros(13, 32)
    save_file(w, str(d / "model.safetensors"))


@needs_lerobot
@pytest.mark.parametrize("edit, message", [
    (config_json_edit(type="diffusion"), "policy type 'diffusion' is not supported"),
    (config_json_edit(**{"input_features/observation.state/shape": [6]}), "observation.state shape"),
    (config_json_edit(**{"output_features/action/shape": [7]}), "action shape"),
    (config_json_edit(dim_model=64), "has shape"),
    (config_json_edit(pre_norm=True), "pre_norm"),
    (lambda d: (d / "policy_preprocessor.json").unlink(), "policy_preprocessor.json is missing"),
    (lambda d: (d / "policy_postprocessor.json").unlink(), "policy_postprocessor.json is missing"),
    (lambda d: next(d.glob("policy_preprocessor_step_*.safetensors")).unlink(),
     "statistics file .* is missing"),
    (_stat_edit("observation.state.std", float("nan")), "observation.state.std is not finite"),
    (_stat_edit("observation.images.top.mean", float("inf")), "images.top.mean is not finite"),
    (_weights_edit, "model.action_head.weight has shape"),
    (lambda d: (d / "model.safetensors").write_bytes(b"\x80\x04K\x01."),  # a pickle
     "not a readable safetensors file"),
])
def test_bad_folders_are_refused_in_one_line(reference, tmp_path, edit, message):
    folder = _broken(reference["chunked_vae"][0], tmp_path / "bad", edit)
    with pytest.raises(LeRobotCheckpointError, match=message) as info:
        LeRobotActPolicy(folder)
    assert "\n" not in str(info.value)


@pytest.mark.parametrize("changes, message", [
    ({"type": "pi0"}, "policy type 'pi0'"),
    ({"input_features": {"observation.state": {"type": "STATE", "shape": [6]},
                         "observation.images.top": {"type": "VISUAL", "shape": [3, 8, 8]}}},
     "observation.state shape \\[6\\]"),
    ({"input_features": {"observation.state": {"type": "STATE", "shape": [14]}}},
     "needs camera images"),
    ({"dim_model": 10**9}, "dim_model must be an integer"),
])
def test_config_refusals_without_lerobot(tmp_path, changes, message):
    cfg = {"type": "act", "n_obs_steps": 1, "chunk_size": 8, "n_action_steps": 8,
           "dim_model": 32, "n_heads": 2, "dim_feedforward": 64, "n_encoder_layers": 1,
           "n_decoder_layers": 1, "n_vae_encoder_layers": 1, "latent_dim": 4, "use_vae": True,
           "input_features": {"observation.state": {"type": "STATE", "shape": [14]},
                              "observation.images.top": {"type": "VISUAL", "shape": [3, 8, 8]}},
           "output_features": {"action": {"type": "ACTION", "shape": [14]}},
           "normalization_mapping": {"VISUAL": "MEAN_STD", "STATE": "MEAN_STD",
                                     "ACTION": "MEAN_STD"}}
    cfg.update(changes)
    (tmp_path / "config.json").write_text(json.dumps(cfg))
    save_file({"x": torch.zeros(1)}, str(tmp_path / "model.safetensors"))
    assert is_lerobot_checkpoint(tmp_path)
    with pytest.raises(LeRobotCheckpointError, match=message) as info:
        load_lerobot_checkpoint(tmp_path)
    assert "\n" not in str(info.value)
