"""`act-policy` end to end on a tiny dataset, and its one-line refusals."""
import json

import pytest
from policy_test_utils import REPO_ROOT, TINY, write_dataset

from act_policy_node.cli import main

CPU = str(REPO_ROOT / "config/policy/cpu.yaml")


def _sets(extra=()):
    out = []
    for kv in [*TINY, *extra]:
        out += ["--set", kv]
    return out


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    root = tmp_path_factory.mktemp("cli")
    data = write_dataset(root / "data", n_episodes=6, steps=16, planted=True)
    rc = main(["train", "--config", CPU, "--variant", "encoder", "--data", str(data), "--seed", "0",
               "--steps", "3", "--out", str(root / "run"), "--beta", "0", "--no-progress",
               *_sets()])
    assert rc == 0
    return root, data


def test_train_probe_info(trained, capsys):
    root, data = trained
    assert (root / "run/final.safetensors").is_file() and (root / "run/best.json").is_file()
    meta = json.loads((root / "run/final.json").read_text())
    assert meta["config"]["beta"] == 0.0 and meta["variant"] == "encoder"
    capsys.readouterr()
    assert main(["probe", str(root / "run/final"), "--data", str(data), "--json",
                 str(root / "probe.json"), "--starts-per-episode", "3"]) == 0
    table = capsys.readouterr().out
    assert "z-advantage (%)" in table and "active units" in table
    res = json.loads((root / "probe.json").read_text())
    assert res["n_inputs"] == 18 and res["planted_choice"]["accuracy"] is not None
    assert main(["info", str(root / "run/final.safetensors"), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["variant"] == "encoder" and len(info["sha256"]) == 64
    assert info["parameters"] > info["encoder_parameters"] > 0


def _one_line_error(capsys, argv):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("act-policy: error:") and err.count("\n") == 1
    return err


def test_bad_inputs_fail_in_one_line_and_overwrite_nothing(trained, tmp_path, capsys):
    root, data = trained
    _one_line_error(capsys, ["info", str(tmp_path / "missing")])
    bad_yaml = tmp_path / "bad.yaml"
    bad_yaml.write_text("hidden_dim: [256\n")
    _one_line_error(capsys, ["train", "--config", str(bad_yaml), "--data", str(data),
                             "--out", str(tmp_path / "never")])
    assert not (tmp_path / "never").exists()
    _one_line_error(capsys, ["train", "--config", CPU, "--data", str(tmp_path / "nodata"),
                             "--out", str(tmp_path / "never")])
    # A checkpoint whose config no longer matches its weights: refused, JSON left as it was.
    meta = json.loads((root / "run/final.json").read_text())
    meta["config"]["ff_dim"] = 128
    (tmp_path / "bad.json").write_text(json.dumps(meta))
    (tmp_path / "bad.safetensors").write_bytes((root / "run/final.safetensors").read_bytes())
    (tmp_path / "out.json").write_text("keep me")
    err = _one_line_error(capsys, ["probe", str(tmp_path / "bad"), "--data", str(data),
                                   "--json", str(tmp_path / "out.json")])
    assert "shape mismatch" in err and (tmp_path / "out.json").read_text() == "keep me"
    # Resuming into a run directory with another config is refused before training.
    before = (root / "run/final.safetensors").read_bytes()
    _one_line_error(capsys, ["train", "--config", CPU, "--data", str(data), "--steps", "4",
                             "--out", str(root / "run"), "--no-progress", *_sets(["ff_dim=48"])])
    assert (root / "run/final.safetensors").read_bytes() == before
