"""Helpers shared by the orchestrator tests (a uniquely named module, not conftest)."""
import json
import pathlib

import yaml

from act_sim_node.core.config import load_sim_config

REPO_ROOT = pathlib.Path(__file__).resolve().parents[3]


def write_checkpoint_files(root: pathlib.Path, stem: str) -> str:
    """Create empty <stem>.safetensors and <stem>.json under `root`; return `stem`."""
    base = root / stem
    base.parent.mkdir(parents=True, exist_ok=True)
    base.with_name(base.name + ".safetensors").write_bytes(b"weights")
    base.with_name(base.name + ".json").write_text("{}")
    return stem


def experiment_values(root: pathlib.Path, suite_path: str, task: str = "transfer_cube") -> dict:
    """A valid two-arm, two-seed experiment mapping whose checkpoint files exist under `root`."""
    (root / "config").mkdir(parents=True, exist_ok=True)
    (root / "config/sim_cpu.yaml").write_text("task: transfer_cube\n")
    arms = []
    for name in ("with_encoder", "without_encoder"):
        arms.append({"name": name, "policy": "act", "execution": "temporal_ensemble",
                     "checkpoints": {s: write_checkpoint_files(root, f"runs/{name}_s{s}/best")
                                     for s in (0, 1)}})
    return {"name": "ablation", "task": task, "pose_suite": suite_path, "arms": arms,
            "compare": ["with_encoder", "without_encoder"]}


def write_yaml(path: pathlib.Path, values) -> pathlib.Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(yaml.safe_dump(values, sort_keys=False))
    return path


def write_episode(experiment_dir: pathlib.Path, arm: str, seed: int, pose: int, rewards,
                  task: str = "transfer_cube", experiment: str = "ablation", folder=None,
                  bag_files: bool = True, **extra) -> pathlib.Path:
    """Write one episode.json the way the runner does (schema act-episode/1), with every key
    of core/episode_record.py, and (`bag_files`) stand-in metadata.yaml and .mcap files: the
    report counts only finished bags but does not open them."""
    folder = experiment_dir / (folder or f"{arm}/seed{seed}/pose{pose}")
    folder.mkdir(parents=True, exist_ok=True)
    record = {
        "format": "act-episode/1", "experiment": experiment, "experiment_hash": "e" * 64,
        "task": task, "arm": arm, "seed": seed, "pose_index": pose,
        "initial_pose": [0.1, 0.5, 0.05, 1.0, 0.0, 0.0, 0.0],
        "pose_suite": f"config/poses/{task}_50.yaml", "pose_suite_hash": "p" * 64,
        "policy": "act", "checkpoint": f"runs/{arm}_s{seed}/best",
        "checkpoint_sha256": f"{arm}-{seed}", "execution": "chunked", "n_action_steps": 100,
        "ensemble_k": 0.01, "episode_length_steps": len(rewards), "code_revision": "abc123",
        "rewards": list(rewards), "max_reward": max(rewards), "success": max(rewards) == 4,
        "stages_reached": [max(rewards) >= s for s in range(1, 5)], "wall_time_s": 1.0,
        "bag": f"{folder.name}.mcap", "record_images": "every_k", "record_every_k": 20,
        "sim_episode_id": 0,
        "sim_config": load_sim_config(REPO_ROOT / "config/sim_cpu.yaml", {"task": task}).to_dict(),
    }
    record["frame_sha256"] = {cam: [None] * (len(rewards) + 1) for cam in record["sim_config"]["cameras"]}
    record.update(extra)
    path = folder / "episode.json"
    path.write_text(json.dumps(record))
    if bag_files:
        (folder / "metadata.yaml").write_text("rosbag2_bagfile_information: {}\n")
        (folder / record["bag"]).write_bytes(b"")
    return path
