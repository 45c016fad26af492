"""Hostile and broken files (issue 10, item 4): each refused in one line, before harm is done.

- a sidecar with NaN/inf normalization statistics or a std <= 0 (it would serve NaN commands);
- a sidecar declaring a much larger model than its weights (checked against the safetensors
  header before any model is allocated);
- a dataset with NaN/inf qpos or actions (it would train into NaN statistics);
- a non-finite training loss (the run stops, nothing from that step is written);
- a torn `last` checkpoint (weights, sidecar, optimizer state of different steps).
The CLI cases run the installed `act-policy` and `ros2 run act_policy_node policy`.
"""
import json
import os
import re
import subprocess
import sys

import h5py
import numpy as np
import pytest
import torch
from policy_test_utils import REPO_ROOT, TINY, write_dataset

from act_policy_node.core.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from act_policy_node.core.model import ACT
from act_policy_node.core.normalization import NormStats
from act_policy_node.training.trainer import NonFiniteLossError, Trainer

CPU = str(REPO_ROOT / "config/policy/cpu.yaml")
ROS2 = [sys.executable, str(REPO_ROOT / "scripts/bin/ros2")]


def _checkpoint(tmp_path, cfg, name="ck"):
    torch.manual_seed(0)
    norm = NormStats(np.zeros(cfg.state_dim), np.ones(cfg.state_dim),
                     np.zeros(cfg.action_dim), np.ones(cfg.action_dim))
    save_checkpoint(tmp_path / name, ACT(cfg), norm, {"seed": 0, "step": 0})
    return tmp_path / name


def _patch_sidecar(stem, change):
    meta = json.loads(stem.with_suffix(".json").read_text())
    change(meta)
    stem.with_suffix(".json").write_text(json.dumps(meta))  # json writes NaN/Infinity literals


def _cli(*args, timeout=300):
    return subprocess.run(["act-policy", *map(str, args)], capture_output=True, text=True,
                          timeout=timeout)


def _assert_one_line(out, *needles):
    assert out.returncode == 2, (out.returncode, out.stderr[-2000:])
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("act-policy: error:"), out.stderr[-2000:]
    for needle in needles:
        assert needle in lines[0], lines[0]
    return lines[0]


# ------------------------------------------------------------------ normalization statistics
@pytest.mark.parametrize("field, value, needle", [
    ("action_std", float("nan"), "non-finite"), ("qpos_std", float("inf"), "non-finite"),
    ("action_mean", float("-inf"), "non-finite"), ("qpos_mean", "nan", "non-finite"),
    ("qpos_std", 0.0, "must be > 0"), ("action_std", -1.0, "must be > 0"),
])
def test_bad_normalization_statistics_are_refused(tmp_path, tiny_cfg, field, value, needle):
    stem = _checkpoint(tmp_path, tiny_cfg)
    _patch_sidecar(stem, lambda m: m["normalization"][field].__setitem__(3, value))
    with pytest.raises(CheckpointError, match=needle) as err:
        load_checkpoint(stem)
    assert field in str(err.value) and "dimension 3" in str(err.value) and "\n" not in str(err.value)


def test_cli_and_node_refuse_a_nan_sidecar(tmp_path, tiny_cfg):
    stem = _checkpoint(tmp_path, tiny_cfg)
    _patch_sidecar(stem, lambda m: m["normalization"]["action_std"].__setitem__(0, float("nan")))
    _assert_one_line(_cli("info", stem), "action_std", "non-finite")
    node = subprocess.run([*ROS2, "run", "act_policy_node", "policy", "--ros-args",
                           "-p", f"checkpoint:={stem}"], capture_output=True, text=True, timeout=300)
    assert node.returncode == 2, node.stderr[-2000:]
    assert re.search(r"policy: error: .*action_std has 1 non-finite", node.stderr), node.stderr[-2000:]


# ------------------------------------------------------------------ sidecar vs safetensors header
def test_a_sidecar_declaring_a_huge_model_is_refused_before_allocating(tmp_path, tiny_cfg):
    """A sidecar claiming ~1.7 GB of parameters beside the tiny weights: the header check
    refuses it without building the model: the CLI's peak RSS stays within a few hundred MiB of
    its peak on the genuine checkpoint (the imports alone take ~1 GB, and vary by machine)."""
    stem = _checkpoint(tmp_path, tiny_cfg)

    def info_peak_mib(name: str):
        with open(tmp_path / f"{name}.txt", "w") as errf:
            proc = subprocess.Popen(["act-policy", "info", str(stem)], stdout=subprocess.DEVNULL,
                                    stderr=errf)
            _, status, usage = os.wait4(proc.pid, 0)
        code = os.waitstatus_to_exitcode(status)
        out = subprocess.CompletedProcess(proc.args, code, "", (tmp_path / f"{name}.txt").read_text())
        return out, usage.ru_maxrss / 1024  # Linux: KiB

    good, baseline_mib = info_peak_mib("good")
    assert good.returncode == 0, good.stderr
    _patch_sidecar(stem, lambda m: m["config"].update(hidden_dim=1024, ff_dim=65536))
    with pytest.raises(CheckpointError, match="shape mismatch") as err:
        load_checkpoint(stem)
    assert "\n" not in str(err.value) and "vs config" in str(err.value)
    out, peak_mib = info_peak_mib("bad")
    _assert_one_line(out, "weights do not match the config", "shape mismatch")
    assert peak_mib < baseline_mib + 400, (f"act-policy info peaked at {peak_mib:.0f} MiB against "
                                           f"{baseline_mib:.0f} MiB for the genuine checkpoint: the model was built")


def test_layer_counts_and_dtypes_are_checked_against_the_header(tmp_path, tiny_cfg):
    stem = _checkpoint(tmp_path, tiny_cfg)
    # (10**7 layers would take the old loader many GB and minutes; 500 of width 32 is enough.)
    _patch_sidecar(stem, lambda m: m["config"].update(enc_layers=500))
    with pytest.raises(CheckpointError, match="declares 502 transformer layers"):
        load_checkpoint(stem)
    # A buffer stored in another dtype than the model's (parameters may be bf16/f16: exports).
    from safetensors.torch import load_file, save_file
    stem2 = _checkpoint(tmp_path, tiny_cfg, "ck2")
    state = load_file(str(stem2.with_suffix(".safetensors")))
    key = next(k for k in state if k.endswith("num_batches_tracked"))
    state[key] = state[key].to(torch.float32)
    save_file(state, str(stem2.with_suffix(".safetensors")))
    with pytest.raises(CheckpointError, match=f"{re.escape(key)} is stored as F32, expected I64"):
        load_checkpoint(stem2)


# ------------------------------------------------------------------ datasets
@pytest.mark.parametrize("field, value", [("/action", np.nan), ("/observations/qpos", np.inf)])
def test_a_dataset_with_non_finite_values_is_refused(tmp_path, field, value):
    data = write_dataset(tmp_path / "data", n_episodes=4, steps=12)
    with h5py.File(data / "episode_2.hdf5", "r+") as f:
        arr = f[field][()]
        arr[5, 3] = value
        f[field][...] = arr
    sets = [x for kv in TINY for x in ("--set", kv)]
    out = _cli("train", "--config", CPU, "--variant", "encoder", "--data", data, "--seed", 0,
               "--steps", 2, "--out", tmp_path / "run", "--no-progress", *sets)
    line = _assert_one_line(out, "episode_2.hdf5", "episode 2", field, "non-finite",
                            "step 5 dimension 3")
    assert "Traceback" not in line and not (tmp_path / "run").exists()


# ------------------------------------------------------------------ training loss
def test_training_stops_on_a_non_finite_loss(tiny_data, tmp_path, tiny_cfg):
    """An absurd learning rate makes the loss overflow within a few steps: the run stops with
    one line naming the step; no checkpoint of that step (nor final/last after it) exists."""
    cfg = tiny_cfg.replace(lr=1e30, lr_backbone=1e30, steps=8, checkpoint_every_steps=1,
                           val_every_steps=0, bf16_autocast=False)
    trainer = Trainer(cfg, tiny_data, tmp_path / "run", progress=False)
    with pytest.raises(NonFiniteLossError, match=r"non-finite training loss at step (\d+)") as err:
        trainer.run()
    assert "\n" not in str(err.value)
    step = int(re.search(r"at step (\d+)", str(err.value)).group(1))
    assert 1 <= step < cfg.steps and trainer.step == step
    names = {p.name for p in (tmp_path / "run").iterdir()}
    assert f"step_{step:06d}.json" in names  # the last good step (checkpoint every step)
    assert f"step_{step + 1:06d}.json" not in names and "final.json" not in names
    last = json.loads((tmp_path / "run/last.json").read_text())
    assert last["provenance"]["step"] == step
    weights = load_checkpoint(tmp_path / "run/last").model.state_dict().values()
    assert all(bool(torch.isfinite(v).all()) for v in weights)


# ------------------------------------------------------------------ torn resume state
LAST = ("last.safetensors", "last.json", "last.state.safetensors", "last.state.json")


def test_a_torn_last_checkpoint_is_refused_on_resume(tiny_data, tmp_path, tiny_cfg, capsys):
    """Weights, sidecar or optimizer state (both files, or only its tensors) of step 2 beside
    the rest of step 4's `last`: each refused in one line by `act-policy train` (the installed
    executable for the first, the same CLI in process for the rest), nothing written."""
    from act_policy_node.cli import main

    cfg = tiny_cfg.replace(steps=2, val_every_steps=0, checkpoint_every_steps=0)
    run = tmp_path / "run"
    Trainer(cfg, tiny_data, run, progress=False).run()
    step2 = {name: (run / name).read_bytes() for name in LAST}
    Trainer(cfg.replace(steps=4), tiny_data, run, progress=False).run()  # last is now step 4
    step4 = {name: (run / name).read_bytes() for name in LAST}
    sets = [x for kv in [*TINY, "val_every_steps=0", "checkpoint_every_steps=0"] for x in ("--set", kv)]
    argv = ["train", "--config", CPU, "--data", str(tiny_data), "--seed", "0", "--steps", "6",
            "--out", str(run), "--no-progress", *sets]
    swaps = {"weights": ["last.safetensors"], "sidecar": ["last.json"],
             "optimizer": ["last.state.safetensors", "last.state.json"],
             "optimizer_tensors": ["last.state.safetensors"]}
    for torn, names in swaps.items():
        files = {**step4, **{n: step2[n] for n in names}}
        for name, data in files.items():
            (run / name).write_bytes(data)
        if torn == "weights":
            _assert_one_line(_cli(*argv), "torn resume state")
        else:
            capsys.readouterr()
            assert main(argv) == 2, torn
            err = capsys.readouterr().err
            assert err.count("\n") == 1 and "torn resume state" in err, (torn, err)
        assert {name: (run / name).read_bytes() for name in LAST} == files, torn  # nothing written
        assert not (run / "step_000005.json").exists()
    for name, data in step4.items():  # the intact set resumes
        (run / name).write_bytes(data)
    assert Trainer(cfg.replace(steps=6), tiny_data, run, progress=False).step == 4


def test_an_intact_last_checkpoint_still_resumes(tiny_data, tmp_path, tiny_cfg):
    from act_policy_node.core.checkpoint import verify_train_state

    cfg = tiny_cfg.replace(steps=2, val_every_steps=0, checkpoint_every_steps=0)
    Trainer(cfg, tiny_data, tmp_path / "run", progress=False).run()
    assert verify_train_state(tmp_path / "run/last") == 2
    prov = json.loads((tmp_path / "run/last.json").read_text())["provenance"]
    assert re.fullmatch(r"[0-9a-f]{64}", prov["weights_sha256"])
    assert "weights_sha256" not in json.loads((tmp_path / "run/final.json").read_text())["provenance"]
    resumed = Trainer(cfg.replace(steps=3), tiny_data, tmp_path / "run", progress=False)
    assert resumed.resuming and resumed.step == 2
