"""scripts/ablation_table.py as a user runs it: two tiny experiments (chunked and ensembled)
whose zoo has one of its two seeds trained; the trained seed is run through the real nodes,
audited, and joined in one conditions table; a bag that fails its audit stops the script
before a table is written."""
import json
import subprocess
import sys

import pytest

from nodeproc import ROOT
from tiny_policy import H, W, train_tiny

SCRIPT = ROOT / "scripts/ablation_table.py"
STEPS = 10


@pytest.fixture(scope="module")
def experiments(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("table")
    checkpoints = {variant: train_tiny(tmp, variant, 0) for variant in ("encoder", "no_encoder")}
    (tmp / "sim.yaml").write_text(f"cameras: [top]\nimage_height_px: {H}\nimage_width_px: {W}\n")
    configs = []
    for name, execution in (("tiny_chunked", "chunked"), ("tiny_ensembled", "temporal_ensemble")):
        exp = {"name": name, "task": "transfer_cube", "pose_suite": str(ROOT / "config/poses/transfer_cube_50.yaml"),
               "pose_indices": [0, 1], "episode_length_steps": STEPS, "sim_config": str(tmp / "sim.yaml"),
               "arms": [{"name": arm, "policy": "act", "execution": execution,
                         # seed 1 is "not trained yet": its checkpoint does not exist
                         "checkpoints": {0: str(checkpoints[variant]), 1: str(tmp / f"{variant}_s1/final")}}
                        for arm, variant in (("with_encoder", "encoder"), ("without_encoder", "no_encoder"))],
               "compare": ["with_encoder", "without_encoder"]}
        path = tmp / f"{name}.yaml"
        path.write_text(json.dumps(exp))
        configs.append(str(path))
    return tmp, configs


def table(configs, *args, cwd):
    return subprocess.run([sys.executable, str(SCRIPT), "--experiments", *configs, "--workers", "1", *args],
                          capture_output=True, text=True, cwd=cwd, timeout=900)


def test_plan_names_the_trained_seeds_and_runs_nothing(experiments):
    tmp, configs = experiments
    out = table(configs, "--bags", "bags", "--plan", cwd=tmp)
    assert out.returncode == 0, out.stderr
    assert "tiny_chunked: seeds [1] not trained yet; running seeds [0]" in out.stdout
    assert "act-eval audit bags/tiny_ensembled --seed 0" in out.stdout
    assert "act-eval conditions bags/tiny_chunked bags/tiny_ensembled --out OUT" in out.stdout
    assert not (tmp / "bags").exists()


@pytest.fixture(scope="module")
def tabled(experiments):
    """The script run once over both experiments: (tmp, configs, its CompletedProcess)."""
    tmp, configs = experiments
    return tmp, configs, table(configs, "--bags", "bags", "--out", "table", cwd=tmp)


def test_runs_audits_and_tables_the_trained_seeds(tabled):
    tmp, configs, out = tabled
    assert out.returncode == 0, out.stdout + out.stderr
    assert out.stdout.count(": PASS: 4 of 4 bag(s) pass") == 2, out.stdout
    record = json.loads((tmp / "table/runs.json").read_text())
    assert [e["name"] for e in record["experiments"]] == ["tiny_chunked", "tiny_ensembled"]
    assert all(e["trained"] == [0] and [s["returncode"] for s in e["steps"]] == [0, 0]
               for e in record["experiments"])
    rows = json.loads((tmp / "table/conditions.json").read_text())
    assert "temporal_ensemble" in json.dumps(rows) and "chunked" in json.dumps(rows)
    assert (tmp / "table/conditions.md").is_file() and (tmp / "table/conditions.png").is_file()
    for name in ("tiny_chunked", "tiny_ensembled"):   # 2 arms x seed 0 x 2 poses, no seed 1
        assert len(list((tmp / "bags" / name).glob("*/seed0/pose*/episode.json"))) == 4
        assert not list((tmp / "bags" / name).glob("*/seed1"))


def test_a_failed_audit_stops_before_the_table(tabled):
    tmp, configs, first = tabled
    assert first.returncode == 0, first.stdout + first.stderr
    episode = sorted((tmp / "bags/tiny_chunked").glob("with_encoder/seed0/pose*/episode.json"))[0]
    meta = json.loads(episode.read_text())
    # A claimed success the bag's /reward messages do not show (self-consistent, so the run
    # skips it as finished and only the audit's re-scoring can catch it).
    meta.update(rewards=[4] * len(meta["rewards"]), max_reward=4, success=True, stages_reached=[True] * 4)
    episode.write_text(json.dumps(meta))
    out = table(configs, "--bags", "bags", "--out", "table2", cwd=tmp)
    assert out.returncode == 1
    assert "tiny_chunked: audit failed (exit 1); the table is not written" in out.stderr
    assert not (tmp / "table2").exists()
