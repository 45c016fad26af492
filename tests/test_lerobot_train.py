"""scripts/train_lerobot.py, a smoke run: two tiny demos exported with `act-sim export-lerobot`
(the session's export, root conftest.py's lerobot_export_run),
LeRobot's own trainer (`lerobot-train`, in ACT_LEROBOT_PYTHON) for 2 steps at a tiny size, then
rerun with 3 steps (resumes from `checkpoints/last`), then its checkpoint is served by our
loader and starts the real policy node (`ros2 run act_policy_node policy`)."""
import json
import os
import signal
import subprocess
import sys
import time

import pytest

from act_policy_node.core.policy_loader import load_policy
from nodeproc import ROOT

sys.path.insert(0, str(ROOT / "src/act_sim_node/test"))
from test_lerobot_export import HAVE_LEROBOT  # noqa: E402

pytestmark = pytest.mark.skipif(
    not HAVE_LEROBOT and os.environ.get("ACT_REQUIRE_LEROBOT") != "1",
    reason="ACT_LEROBOT_PYTHON does not name LeRobot's Python (scripts/setup_lerobot_env.sh)")
TINY = ["image_height_px=12", "image_width_px=16", "camera_names=[top,angle]", "hidden_dim=32",
        "n_heads=2", "ff_dim=64", "enc_layers=1", "dec_layers=1", "vae_enc_layers=1", "latent_dim=4",
        "chunk_size_steps=4", "batch_size=2", "checkpoint_every_steps=1", "val_every_steps=1",
        "num_workers=0"]


def fake_zoo(folder, dataset_hash, task="transfer_cube"):
    """A zoo whose one run's sidecar says it trained on `dataset_hash` (what the trainer's
    same-data check reads: provenance.dataset_hash, provenance.task)."""
    (folder / "cpu_no_encoder_s0").mkdir(parents=True)
    (folder / "cpu_no_encoder_s0/best.json").write_text(json.dumps(
        {"provenance": {"dataset_hash": dataset_hash, "task": task}, "export": {"reproduce": []}}))
    return folder


def source_hash(dataset):
    return json.loads((dataset / "meta/act_harness.json").read_text())["source_content_hash"]


def train(tmp_path, dataset, steps, zoo=None, *extra):
    zoo = zoo or fake_zoo(tmp_path / "zoo", source_hash(dataset))
    cmd = [sys.executable, str(ROOT / "scripts/train_lerobot.py"), "--dataset", str(dataset),
           "--out", str(tmp_path / "run"), "--variant", "no_encoder", "--seed", "0", "--zoo", str(zoo),
           *extra, *[a for s in TINY + [f"steps={steps}"] for a in ("--set", s)]]
    env = dict(os.environ, HF_HOME=str(tmp_path / "hf"))
    return subprocess.run(cmd, capture_output=True, text=True, timeout=1200, env=env)


def test_lerobot_trainer_makes_a_checkpoint_our_node_serves(lerobot_export_run, tmp_path):
    # the dataset: the session's export of make_demos (root conftest.py), also round-tripped
    out = lerobot_export_run["proc"]
    assert out.returncode == 0, out.stderr[-2000:]
    first = train(tmp_path, lerobot_export_run["dataset"], 2)
    assert first.returncode == 0, first.stdout[-2000:] + first.stderr[-3000:]
    assert "settings LeRobot cannot match" in first.stdout and "backbone_norm" in first.stdout
    assert "demonstrations are those our zoo trained on" in first.stdout
    second = train(tmp_path, lerobot_export_run["dataset"], 3, tmp_path / "zoo")
    assert second.returncode == 0, second.stdout[-2000:] + second.stderr[-3000:]
    assert "resuming" in second.stdout
    state = tmp_path / "run/checkpoints/last/training_state/training_step.json"
    assert json.loads(state.read_text())["step"] == 3
    ckpt = tmp_path / "run/checkpoints/last/pretrained_model"
    policy = load_policy(ckpt)
    assert sorted(policy.camera_names) == ["angle", "top"]
    assert policy.config.variant == "no_encoder" and policy.config.hidden_dim == 32
    node = subprocess.Popen([sys.executable, str(ROOT / "scripts/bin/ros2"), "run", "act_policy_node", "policy",
                             "--ros-args", "-p", f"checkpoint:={ckpt}"], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, start_new_session=True)
    try:
        deadline, log = time.time() + 300, ""
        while time.time() < deadline and "serving" not in log and node.poll() is None:
            log += node.stdout.readline()
        assert "serving" in log and policy.sha256[:12] in log, log
    finally:
        os.killpg(node.pid, signal.SIGINT)
        node.wait(timeout=30)


def test_other_demonstrations_than_the_zoos_are_refused_unless_allowed(lerobot_export_run, tmp_path):
    dataset = lerobot_export_run["dataset"]
    assert lerobot_export_run["proc"].returncode == 0
    zoo = fake_zoo(tmp_path / "zoo", "f" * 64)
    out = train(tmp_path, dataset, 2, zoo)
    assert out.returncode == 2 and out.stderr.strip().count("\n") == 0, out.stdout + out.stderr
    assert source_hash(dataset)[:12] in out.stderr and "f" * 12 in out.stderr
    assert "Test CPU" in out.stderr and "--allow-other-data" in out.stderr, out.stderr
    assert not (tmp_path / "run").exists()           # LeRobot never started
    sys.path.insert(0, str(ROOT / "scripts"))
    import train_lerobot

    note = train_lerobot.check_same_data(dataset, zoo, allow_other=True)
    assert "training on them anyway" in note
    # another task's runs do not count; a dataset without our provenance file is named as such
    other = fake_zoo(tmp_path / "zoo_insertion", source_hash(dataset), task="insertion")
    assert "has no transfer_cube runs" in train_lerobot.check_same_data(dataset, other, allow_other=False)
    bare = tmp_path / "bare"
    (bare / "meta").mkdir(parents=True)
    assert "no meta/act_harness.json" in train_lerobot.check_same_data(bare, zoo, allow_other=False)
    (bare / "meta/act_harness.json").write_text(json.dumps({"source_content_hash": None, "task": "transfer_cube"}))
    assert "names no content hash" in train_lerobot.check_same_data(bare, zoo, allow_other=False)
    for forged in ("{", "[1]", '{"task": "transfer_cube"}'):    # truncated, not a mapping, no hash key
        (bare / "meta/act_harness.json").write_text(forged)
        with pytest.raises(ValueError, match="act_harness.json: unreadable"):
            train_lerobot.check_same_data(bare, zoo, allow_other=False)
