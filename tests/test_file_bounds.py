"""Bounds before allocation for every file read (act_sim_node/core/safe_files.py): a FIFO, an
oversized file, deep JSON, a YAML alias bomb, an HDF5 file declaring a huge dataset, LeRobot
folders with a bad eps or statistics, an oversized pose suite or count. Each is refused in one
line naming the bound, fast and without the memory it declares; the CLI cases run the
installed `act-policy`, `act-sim`, `act-eval` and `ros2 run act_policy_node policy`."""
import json
import os
import subprocess
import sys
import time

import h5py
import numpy as np
import pytest
import torch
from safetensors.torch import save_file

from act_eval_orchestrator.core.episode_record import EpisodeRecordError, read_record_text
from act_eval_orchestrator.core.pose_suite import SuiteError, generate_pose_suite, load_pose_suite
from act_policy_node.core.lerobot_checkpoint import policy_config
from act_policy_node.core.lerobot_stats import LeRobotCheckpointError, read_json, read_statistics
from act_policy_node.training.dataset import EpisodeStore
from act_sim_node.core import safe_files
from act_sim_node.core.config import SimConfig
from act_sim_node.core.hdf5_io import read_episode
from act_sim_node.core.lerobot_export import ExportError, read_demo_episode
from act_sim_node.core.typed_config import ConfigError, load_config_file, parse_overrides
from nodeproc import ROOT

BOUND_TEXT = "over the bound of"
SUITE = str(ROOT / "config/poses/transfer_cube_50.yaml")


def alias_bomb(levels: int = 9) -> str:
    """A flow YAML list of `levels` anchors, each naming the previous one 9 times: ~40 bytes a
    level, 9**levels strings once expanded."""
    parts = ["&l1 [x, x, x, x, x, x, x, x, x]"]
    parts += [f"&l{i} [" + ", ".join([f"*l{i - 1}"] * 9) + "]" for i in range(2, levels + 1)]
    return "[" + ", ".join(parts) + "]"


# A small Python spawns the command and reports its peak RSS: a child forked from this test
# process (torch loaded) would count this process's pages in its own peak.
_SPAWN = ("import os, sys; pid = os.posix_spawnp(sys.argv[1], sys.argv[1:], os.environ); "
          "_, status, usage = os.wait4(pid, 0); print(usage.ru_maxrss); "
          "sys.exit(os.waitstatus_to_exitcode(status))")


def run_measured(cmd, timeout=120, **kwargs):
    """(exit status, stderr lines, wall seconds, peak RSS in MB) of a command run to its end."""
    start = time.monotonic()
    proc = subprocess.Popen([sys.executable, "-c", _SPAWN, *map(str, cmd)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True, **kwargs)
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, 9)
        proc.communicate()
        raise AssertionError(f"{cmd[:3]} ran past {timeout} s") from None
    rss_kb = int(out.strip().splitlines()[-1])
    return proc.returncode, err.strip().splitlines(), time.monotonic() - start, rss_kb / 1024


def assert_refused(result, *needles, max_s=60, max_mb=1500):
    code, lines, wall_s, rss_mb = result
    assert code == 2, (code, lines[-20:])
    assert len(lines) == 1, lines[-20:]
    for needle in needles:
        assert needle in lines[0], lines[0]
    assert wall_s < max_s and rss_mb < max_mb, (wall_s, rss_mb)
    return lines[0]


# ------------------------------------------------------------------ plain files, JSON, YAML
def test_a_fifo_a_device_and_an_oversized_file_are_refused_unread(tmp_path):
    fifo = tmp_path / "fifo.json"
    os.mkfifo(fifo)          # opening it for reading would block with no writer
    with pytest.raises(safe_files.FileBoundError, match="is not a regular file"):
        safe_files.read_bytes(fifo, 100)
    (tmp_path / "zero.yaml").symlink_to("/dev/zero")   # an endless file
    with pytest.raises(ConfigError, match="zero.yaml: is not a regular file"):
        safe_files.read_bytes(tmp_path / "zero.yaml", 100, ConfigError, follow_symlinks=True)
    with pytest.raises(EpisodeRecordError, match="symbolic link"):
        read_record_text(tmp_path / "zero.yaml")
    big = tmp_path / "big.json"
    big.write_bytes(b" " * 101)
    with pytest.raises(safe_files.FileBoundError, match=f"size {BOUND_TEXT} 100 bytes.*ACT_FILE_LIMITS_SCALE"):
        safe_files.read_bytes(big, 100)
    assert safe_files.read_bytes(big, 101) == b" " * 101


def test_the_scale_variable_raises_every_bound_and_refuses_nonsense(tmp_path, monkeypatch):
    big = tmp_path / "big.json"
    big.write_bytes(b" " * 150)
    monkeypatch.setenv(safe_files.SCALE_ENV, "2")
    assert len(safe_files.read_bytes(big, 100)) == 150
    monkeypatch.setenv(safe_files.SCALE_ENV, "0")
    with pytest.raises(safe_files.FileBoundError, match="ACT_FILE_LIMITS_SCALE='0': expected an integer"):
        safe_files.read_bytes(big, 100)


def test_deep_json_is_refused_without_recursing(tmp_path):
    deep = tmp_path / "config.json"
    deep.write_text("[" * 200_000 + "]" * 200_000)
    start = time.monotonic()
    with pytest.raises(LeRobotCheckpointError, match=f"JSON nesting depth 200000 {BOUND_TEXT} 100"):
        read_json(deep)
    assert time.monotonic() - start < 1.0
    assert safe_files.json_nesting_depth('{"a": "[[[[\\"[", "b": [[1], {}]}') == 3   # brackets in strings do not count
    deep.write_text("[]")
    with pytest.raises(LeRobotCheckpointError, match="expected a JSON object, got list"):
        read_json(deep)


def test_a_yaml_alias_bomb_is_refused_before_it_is_built(tmp_path):
    path = tmp_path / "sim.yaml"
    path.write_text(f"task: {alias_bomb()}\n")
    assert path.stat().st_size < 500
    start = time.monotonic()
    with pytest.raises(ConfigError, match=f"sim.yaml: YAML node count with aliases expanded {BOUND_TEXT} 1000000"):
        load_config_file(SimConfig, path)
    with pytest.raises(ConfigError, match=f"override 'task': YAML node count .*{BOUND_TEXT}"):
        parse_overrides([f"task={alias_bomb()}"])
    assert time.monotonic() - start < 1.0
    with pytest.raises(ConfigError, match="recursive structure"):
        parse_overrides(["task=&a [*a]"])
    with pytest.raises(ConfigError, match=f"YAML nesting depth {BOUND_TEXT} 100"):
        parse_overrides(["task=" + "[" * 100_000 + "]" * 100_000])
    # aliases within the bounds still work
    assert parse_overrides(["cameras=[&c top, *c]"]) == {"cameras": ["top", "top"]}


# ------------------------------------------------------------------ HDF5
def hdf5_bomb(path, steps=300_000_000):
    """A small file whose /observations/qpos and /action declare (steps, 14) float64 (33.6 GB
    at 3e8 steps): chunked, so only the chunks written take space."""
    with h5py.File(path, "w") as f:
        f.attrs["sim"] = True
        for name in ("/observations/qpos", "/observations/qvel", "/action"):
            f.create_dataset(name, shape=(steps, 14), dtype="f8", chunks=(1000, 14))
            f[name][:1000] = np.zeros((1000, 14))
        f.create_dataset("/observations/images/top", shape=(steps, 24, 32, 3), dtype="u1",
                         chunks=(1, 24, 32, 3))
    return path


def test_an_hdf5_file_declaring_a_huge_dataset_is_refused_from_its_metadata(tmp_path):
    path = hdf5_bomb(tmp_path / "episode_0.hdf5")
    assert path.stat().st_size < 2_000_000
    start = time.monotonic()
    with pytest.raises(safe_files.FileBoundError, match=f"episode_0.hdf5: observations/.*: shape \\(300000000, "
                                                        f".*300000000 steps {BOUND_TEXT} 100000"):
        read_episode(path)
    with pytest.raises(ExportError, match=f"episode_0.hdf5: observations/qpos: shape \\(300000000, 14\\): "
                                          f"300000000 steps {BOUND_TEXT} 100000"):
        read_demo_episode(path)
    with pytest.raises(ValueError, match=f"{BOUND_TEXT} 100000"):
        EpisodeStore(tmp_path, ["top"])
    assert time.monotonic() - start < 1.0


@pytest.mark.parametrize("shape, dtype, needle", [
    ((10, 14, 2), "f8", "has 3 dimension(s), expected 2"),
    ((10, 100), "f8", f"100 values per step {BOUND_TEXT} 64"),
    ((10, 5000, 64, 3), "u1", f"image side 5000 {BOUND_TEXT} 4096 px"),
    ((100_000, 4096, 4096, 3), "u1", f"bytes {BOUND_TEXT} 4294967296 bytes"),
    ((10, 14), "S8", "dtype |S8 is not a plain"),
])
def test_hdf5_shape_and_dtype_bounds(tmp_path, shape, dtype, needle):
    with h5py.File(tmp_path / "x.hdf5", "w") as f:
        ds = f.create_dataset("d", shape=shape, dtype=dtype, chunks=(1,) + tuple(shape[1:]))
        with pytest.raises(safe_files.FileBoundError) as info:
            safe_files.check_hdf5_dataset(ds, "x.hdf5: d", ndim=2 if "dimension" in needle else len(shape),
                                          kinds="u" if len(shape) == 4 else "fiu")
    assert needle in str(info.value)


# ------------------------------------------------------------------ LeRobot folders
NODE_HW = (48, 64)


def lerobot_folder(folder, eps=1e-8, state_std=1.0, config=None):
    """A LeRobot ACT folder as LeRobot >= 0.4 writes it, less real weights (model.safetensors is
    only named: what is checked here comes before the weights are read): config.json, both
    pipelines and their statistics files."""
    folder.mkdir()
    lr = {"type": "act", "chunk_size": 8, "n_action_steps": 8, "dim_model": 32, "n_heads": 2,
          "dim_feedforward": 64, "n_encoder_layers": 1, "n_decoder_layers": 1,
          "n_vae_encoder_layers": 1, "latent_dim": 4, "use_vae": True,
          "input_features": {"observation.state": {"type": "STATE", "shape": [14]},
                             "observation.images.top": {"type": "VISUAL", "shape": [3, *NODE_HW]}},
          "output_features": {"action": {"type": "ACTION", "shape": [14]}}}
    (folder / "config.json").write_text(json.dumps(lr) if config is None else config)
    (folder / "model.safetensors").write_bytes(b"\0" * 16)
    norm_map = {"STATE": "MEAN_STD", "VISUAL": "MEAN_STD", "ACTION": "MEAN_STD"}
    for pipe, registry, stats in (
            ("policy_preprocessor", "normalizer_processor",
             {"observation.state.mean": torch.zeros(14), "observation.state.std": torch.full((14,), state_std),
              "observation.images.top.mean": torch.zeros(3, 1, 1), "observation.images.top.std": torch.ones(3, 1, 1)}),
            ("policy_postprocessor", "unnormalizer_processor",
             {"action.mean": torch.zeros(14), "action.std": torch.ones(14)})):
        state_file = f"{pipe}_step_0_{registry}.safetensors"
        save_file(stats, str(folder / state_file))
        step = {"registry_name": registry, "config": {"eps": eps, "norm_map": norm_map}, "state_file": state_file}
        (folder / f"{pipe}.json").write_text(json.dumps({"name": pipe, "steps": [step]}))
    return folder


@pytest.mark.parametrize("change, needle", [
    ({"eps": [1e-8]}, "policy_preprocessor.json: eps must be a number in (0, 1], got '[1e-08]'"),
    ({"eps": "nan"}, "eps must be a number in (0, 1], got 'nan'"),
    ({"eps": float("nan")}, "eps must be a number in (0, 1], got 'nan'"),
    ({"state_std": 3e38}, "observation.state.std has a value of magnitude 3e+38, over the bound 1e+06"),
    ({"state_std": -1.0}, "observation.state.std has a negative value"),
    ({"config": "[]"}, "config.json: expected a JSON object, got list"),
    ({"config": "{" * 200_000}, f"JSON nesting depth 200000 {BOUND_TEXT} 100"),
])
def test_a_bad_lerobot_folder_is_refused_in_one_line(tmp_path, change, needle):
    """What load_lerobot_checkpoint reads before the weights: config.json, the statistics."""
    def check(folder):
        lr = read_json(folder / "config.json")
        read_statistics(folder, lr, policy_config(lr).camera_names, {})

    check(lerobot_folder(tmp_path / "good"))   # the same folder, unchanged, passes
    with pytest.raises(LeRobotCheckpointError) as info:
        check(lerobot_folder(tmp_path / "bad", **change))
    assert "\n" not in str(info.value) and needle in str(info.value), str(info.value)


def test_the_policy_node_refuses_a_deep_config_json_with_one_line(tmp_path):
    folder = lerobot_folder(tmp_path / "deep", config="[" * 200_000 + "]" * 200_000)
    line = assert_refused(run_measured(
        [sys.executable, str(ROOT / "scripts/bin/ros2"), "run", "act_policy_node", "policy", "--ros-args",
         "-p", f"checkpoint:={folder}"], timeout=300),
        f"JSON nesting depth 200000 {BOUND_TEXT} 100", max_s=300)
    assert line.startswith("policy: error: ")


def test_act_eval_run_refuses_a_bad_lerobot_arm_before_any_episode(tmp_path):
    """The scripted arm comes first in the grid: without the check its episodes would be
    recorded before the LeRobot arm's node refused the folder."""
    folder = lerobot_folder(tmp_path / "lr", eps="nan")
    exp = {"name": "bounds", "task": "transfer_cube", "pose_suite": SUITE, "pose_indices": [0],
           "episode_length_steps": 5, "sim_config": str(ROOT / "config/sim_cpu.yaml"),
           "compare": ["scripted", "lerobot"],
           "arms": [{"name": "scripted", "policy": "scripted", "seeds": [0]},
                    {"name": "lerobot", "policy": "act", "checkpoints": {0: str(folder)}}]}
    (tmp_path / "exp.yaml").write_text(json.dumps(exp))
    assert_refused(run_measured(["act-eval", "run", str(tmp_path / "exp.yaml"), "--bags", str(tmp_path / "bags"),
                                 "--quiet"], timeout=300, cwd=tmp_path),
                   "arms.lerobot.checkpoints[0]:", "eps must be a number in (0, 1], got 'nan'", max_s=300)
    assert not (tmp_path / "bags").exists()


def test_act_policy_info_refuses_a_deep_sidecar(tmp_path):
    stem = tmp_path / "ck"
    stem.with_suffix(".safetensors").write_bytes(b"\0" * 16)
    stem.with_suffix(".json").write_text("[" * 200_000 + "]" * 200_000)
    line = assert_refused(run_measured(["act-policy", "info", str(stem)], timeout=300),
                          f"ck.json: JSON nesting depth 200000 {BOUND_TEXT} 100", max_s=300)
    assert line.startswith("act-policy: error:")


# ------------------------------------------------------------------ pose suites
def test_a_pose_count_over_the_bound_is_refused_before_drawing():
    start = time.monotonic()
    with pytest.raises(SuiteError, match=f"pose count 100000000 {BOUND_TEXT} 10000"):
        generate_pose_suite("transfer_cube", 100_000_000, 0)
    assert time.monotonic() - start < 1.0


def test_a_suite_file_over_the_bounds_is_refused_before_its_poses_are_checked(tmp_path):
    pose = "[0.0, 0.5, 0.05, 1, 0, 0, 0]"
    many = tmp_path / "many.yaml"
    many.write_text("format: act-pose-suite/1\ntask: transfer_cube\nseed: 0\ncount: 10001\n"
                    "sampler: x\ncontent_hash: x\nposes:\n" + f"- {pose}\n" * 10001)
    with pytest.raises(SuiteError, match=f"many.yaml: pose count 10001 {BOUND_TEXT} 10000"):
        load_pose_suite(many)
    huge = tmp_path / "huge.yaml"
    huge.write_bytes(b"#" * (4 << 20) + b"\n")
    with pytest.raises(SuiteError, match=f"huge.yaml: size {BOUND_TEXT} 4194304 bytes"):
        load_pose_suite(huge)
    bomb = tmp_path / "bomb.yaml"
    bomb.write_text(f"format: act-pose-suite/1\nposes: {alias_bomb()}\n")
    with pytest.raises(SuiteError, match=f"bomb.yaml: YAML node count with aliases expanded {BOUND_TEXT}"):
        load_pose_suite(bomb)
    assert load_pose_suite(SUITE)["count"] == 50


# ------------------------------------------------------------------ the CLIs
def test_act_eval_poses_refuses_a_huge_count(tmp_path):
    assert_refused(run_measured(["act-eval", "poses", "--task", "transfer_cube", "--count", "100000000",
                                 "--seed", "0", "--out", str(tmp_path / "p.yaml")]),
                   f"pose count 100000000 {BOUND_TEXT} 10000", max_s=30, max_mb=300)
    assert not (tmp_path / "p.yaml").exists()


@pytest.mark.parametrize("where", ["file", "set"])
def test_act_eval_run_refuses_an_alias_bomb_config(tmp_path, where):
    exp = {"name": "bounds", "task": "transfer_cube", "pose_suite": SUITE, "pose_indices": [0],
           "episode_length_steps": 5, "sim_config": str(ROOT / "config/sim_cpu.yaml"),
           "arms": [{"name": "scripted", "policy": "scripted", "seeds": [0]}]}
    text = json.dumps(exp)
    if where == "file":
        text = text.replace('"name": "bounds"', f'"name": {alias_bomb()}')
    (tmp_path / "exp.yaml").write_text(text)
    extra = ["--set", f"name={alias_bomb()}"] if where == "set" else []
    assert_refused(run_measured(["act-eval", "run", str(tmp_path / "exp.yaml"), "--bags", str(tmp_path / "bags"),
                                 *extra], cwd=tmp_path),
                   f"YAML node count with aliases expanded {BOUND_TEXT} 1000000", max_s=30, max_mb=300)
    assert not (tmp_path / "bags").exists()


def test_act_policy_train_refuses_an_hdf5_bomb(tmp_path):
    data = tmp_path / "data"
    data.mkdir()
    hdf5_bomb(data / "episode_0.hdf5")
    hdf5_bomb(data / "episode_1.hdf5")
    line = assert_refused(run_measured(
        ["act-policy", "train", "--config", str(ROOT / "config/policy/cpu.yaml"), "--variant", "encoder",
         "--data", str(data), "--seed", "0", "--steps", "2", "--out", str(tmp_path / "run"), "--no-progress",
         "--set", "camera_names=[top]"], timeout=300),
        f"300000000 steps {BOUND_TEXT} 100000", max_s=300)
    assert line.startswith("act-policy: error:")
    assert not (tmp_path / "run").exists()


def test_act_sim_export_lerobot_refuses_an_hdf5_bomb(tmp_path):
    data = tmp_path / "demos"
    data.mkdir()
    hdf5_bomb(data / "episode_0.hdf5")
    (data / "manifest.json").write_text(json.dumps({"task": "transfer_cube", "episodes": [{"file": "episode_0.hdf5"}]}))
    # any existing file passes the interpreter check; the episode is refused before it would run
    line = assert_refused(run_measured(
        ["act-sim", "export-lerobot", str(data), "--out", str(tmp_path / "lr"), "--quiet",
         "--lerobot-python", sys.executable]),
        f"300000000 steps {BOUND_TEXT} 100000", max_s=60, max_mb=500)
    assert "act-sim" in line
    assert not (tmp_path / "lr").exists()


@pytest.mark.parametrize("manifest", ["[" * 300_000, '{"episodes": 3}', '{"episodes": [{"file": 7}]}'])
def test_act_sim_inspect_refuses_a_hostile_manifest_with_one_line(tmp_path, manifest):
    (tmp_path / "manifest.json").write_text(manifest)
    out = subprocess.run(["act-sim", "inspect", str(tmp_path)], capture_output=True, text=True, timeout=120)
    assert out.returncode == 2 and len(out.stderr.strip().splitlines()) == 1, out.stderr
    assert "manifest.json" in out.stderr and "Traceback" not in out.stderr


def test_a_deep_train_state_json_is_a_checkpoint_error(tmp_path):
    from act_policy_node.core.checkpoint import CheckpointError, load_train_state

    stem = tmp_path / "last"
    stem.with_name("last.state.json").write_text("[" * 300_000)
    stem.with_name("last.state.safetensors").write_bytes(b"")
    with pytest.raises(CheckpointError, match="nesting depth"):
        load_train_state(stem, torch.optim.SGD([torch.zeros(1, requires_grad=True)], lr=0.1))


def test_deep_records_in_a_bags_folder_are_one_line_errors(tmp_path):
    """experiment.json, sequential.json and a bag's /harness/episode payload are read within
    the bounds: a deeply nested one is a ValueError naming the file, never a RecursionError."""
    from act_eval_orchestrator.core import sequential
    from act_eval_orchestrator.core.experiment_record import load_experiment_record

    deep = "[" * 300_000
    (tmp_path / "experiment.json").write_text(deep)
    with pytest.raises(ValueError, match="experiment.json: not a valid experiment record .*nesting depth"):
        load_experiment_record(tmp_path)
    (tmp_path / sequential.RECORD_FILE).write_text(deep)
    with pytest.raises(ValueError, match="unreadable sequential record .*nesting depth"):
        sequential.read_record(tmp_path)
    with pytest.raises(ValueError, match="nesting depth"):
        safe_files.parse_json(deep, "/harness/episode", ValueError)
