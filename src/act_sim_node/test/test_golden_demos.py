"""Golden hashes: the first scripted demonstration of each task, bit for bit on every CPU.

Each is episode 0 of `act-sim demos --task TASK --episodes 50 --seed 0 --config
config/sim_cpu.yaml`, the command behind the zoo's training data (content hashes f010e434...
for Transfer Cube, 0cd769e6... for Insertion, zoo/README.md). The sim path has no run-time
dispatched kernel left (core/fixed_order.py); a machine that gives another hash here makes
other demonstrations than the zoo was trained on, and the harness's evidence would not carry
over to it (docs/evaluation.md, Determinism).
"""
import json
import pathlib

import pytest

from act_sim_node.core.config import load_sim_config
from act_sim_node.core.demos import generate_demos
from act_sim_node.core.provenance import cpu_identity

ROOT = pathlib.Path(__file__).resolve().parents[3]
GOLDEN_EPISODE_0 = {task: digest for task, digest in json.loads(
    (ROOT / "tests/fixtures/golden_demos.json").read_text()).items() if not task.startswith("_")}


@pytest.mark.parametrize("task", sorted(GOLDEN_EPISODE_0))
def test_the_first_demo_of_each_task_is_the_zoos_on_this_cpu(task, tmp_path):
    cfg = load_sim_config(ROOT / "config/sim_cpu.yaml", {"task": task})
    manifest = generate_demos(cfg, episodes=1, seed=0, out_dir=tmp_path / task, workers=1, progress=False)
    assert manifest["episodes"][0]["attempt"] == 0
    assert manifest["episodes"][0]["content_hash"] == GOLDEN_EPISODE_0[task], (
        f"{task} demo 0 differs from the golden one on {cpu_identity()}")
