"""`act-eval run --workers 2`: two sim/policy pairs in two ROS domains over one grid give the
same episodes, bit for bit, as one worker."""
import json
import subprocess

import numpy as np

from act_eval_orchestrator.core.bagfile import read_bag_messages
from nodeproc import ROOT

STEPS = 60


def run(tmp_path, name, workers):
    exp = {"name": name, "task": "transfer_cube", "pose_suite": str(ROOT / "config/poses/transfer_cube_50.yaml"),
           "pose_indices": [3, 4, 5, 6], "episode_length_steps": STEPS,
           "sim_config": str(ROOT / "config/sim_cpu.yaml"), "record_images": "none",
           "arms": [{"name": "scripted", "policy": "scripted", "seeds": [0, 1]}]}
    path = tmp_path / f"{name}.yaml"
    path.write_text(json.dumps(exp))
    out = subprocess.run(["act-eval", "run", str(path), "--bags", str(tmp_path / "bags"), "--quiet",
                          "--workers", str(workers)], capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stdout + out.stderr
    return tmp_path / "bags" / name


def contents(folder):
    out = {}
    for meta_path in sorted(folder.glob("scripted/seed*/pose*/episode.json")):
        meta = json.loads(meta_path.read_text())
        states = [m.data for t, _, _, m in read_bag_messages(meta_path.parent, topics=["/sim_state"])]
        out[(meta["seed"], meta["pose_index"])] = (meta["rewards"], np.stack([s[2:] for s in states]))
    return out


def test_two_workers_equal_one(tmp_path):
    one = contents(run(tmp_path, "one", 1))
    two_folder = run(tmp_path, "two", 2)
    two = contents(two_folder)
    assert sorted(one) == sorted(two) and len(one) == 8
    for key in one:
        assert one[key][0] == two[key][0]
        np.testing.assert_array_equal(one[key][1], two[key][1])
    assert (two_folder / "logs" / "worker1.log").is_file()
