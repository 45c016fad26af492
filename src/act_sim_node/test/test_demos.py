import json

import h5py
import numpy as np
import pytest

from act_sim_node.core.config import SimConfig
from act_sim_node.core.demos import DemoRecorder, generate_demos, plan_attempt
from act_sim_node.core.hdf5_io import read_episode
from act_sim_node.core.provenance import cpu_identity


@pytest.mark.parametrize("task", ["transfer_cube", "insertion"])
def test_scripted_demos_succeed_and_reward_stages_follow_the_waypoints(task):
    """A reduced count of the 50-episode target (>= 95% kept): 10 attempts per task."""
    recorder = DemoRecorder(SimConfig(task=task, cameras=[]))
    results = [recorder.record(k, *plan_attempt(task, 123, k, planted=False)) for k in range(10)]
    assert sum(r.success for r in results) >= 9
    for r in results:
        if not r.success:
            continue
        first = [int(np.argmax(r.rewards >= s)) + 1 for s in range(1, 5)]
        assert first == sorted(first)
        if task == "transfer_cube":
            # right gripper reaches the cube after its approach waypoint (t=90); the left
            # touches it only once the right has carried it toward the meeting point (t>=200).
            assert first[0] > 90 and first[2] > 200
        else:
            # both grasps close between t=170 and 220; the peg meets the socket after t=285.
            assert first[0] > 170 and first[2] > 285


def test_generate_demos_layout_manifest_and_no_overwrite(tmp_path):
    cfg = SimConfig(task="transfer_cube", cameras=["top"], image_height_px=24, image_width_px=32,
                    episode_length_steps=400)
    out = tmp_path / "ds"
    manifest = generate_demos(cfg, episodes=2, seed=5, out_dir=out, workers=1, progress=False)
    assert manifest["kept"] == 2 and manifest["attempts"] >= 2
    assert manifest["attempts"] == manifest["kept"] + len(manifest["rejected"])
    on_disk = json.loads((out / "manifest.json").read_text())
    assert on_disk["content_hash"] == manifest["content_hash"]
    assert on_disk["host"] == cpu_identity()     # the demos differ between kinds of CPU
    with h5py.File(out / "episode_0.hdf5", "r") as f:
        assert bool(f.attrs["sim"]) is True
        assert f["/observations/qpos"].shape == (400, 14)
        assert f["/observations/qvel"].shape == (400, 14)
        assert f["/observations/images/top"].shape == (400, 24, 32, 3)
        assert f["/observations/images/top"].dtype == np.uint8
        assert f["/action"].shape == (400, 14)
    ep = read_episode(out / "episode_1.hdf5")
    assert json.loads(ep["attrs"]["initial_pose"]) == manifest["episodes"][1]["initial_pose"]
    # Same seed -> same content.
    again = generate_demos(cfg, episodes=2, seed=5, out_dir=tmp_path / "ds2", workers=2, progress=False)
    assert again["content_hash"] == manifest["content_hash"]
    # Refuses to write into a non-empty folder; the existing dataset is untouched.
    before = (out / "episode_0.hdf5").read_bytes()
    with pytest.raises(FileExistsError):
        generate_demos(cfg, episodes=1, seed=6, out_dir=out, workers=1, progress=False)
    assert (out / "episode_0.hdf5").read_bytes() == before
    assert not list(tmp_path.glob(".ds.partial-*"))


def test_planted_choice_every_attempt_succeeds_and_choice_is_stored(tmp_path):
    cfg = SimConfig(task="transfer_cube", cameras=[])
    manifest = generate_demos(cfg, episodes=6, seed=0, out_dir=tmp_path / "planted",
                              planted_choice=True, workers=2, progress=False)
    assert manifest["attempts"] == manifest["kept"] == 6   # no selection by outcome
    choices = [e["planted_choice"] for e in manifest["episodes"]]
    assert set(choices) == {0, 1}
    with h5py.File(tmp_path / "planted" / "episode_0.hdf5", "r") as f:
        assert int(f.attrs["planted_choice"]) == choices[0]


def test_cpu_identity_names_the_model_and_the_vector_flags_that_set_float_paths():
    amx = "processor\t: 0\nmodel name\t: Xeon A\nflags\t\t: fpu fma avx2 avx512f amx_bf16 amx_tile\n"
    epyc = "processor\t: 0\nmodel name\t: AMD EPYC\nflags\t\t: fpu sse4_2 avx fma avx2\n" \
           "processor\t: 1\nmodel name\t: other\nflags\t\t: fpu avx512f\n"   # the first core counts
    assert cpu_identity(amx) == {"model": "Xeon A", "native_bf16": True,
                                 "vector_flags": ["fma", "avx2", "avx512f", "amx_bf16"]}
    assert cpu_identity(epyc) == {"model": "AMD EPYC", "native_bf16": False,
                                  "vector_flags": ["sse4_2", "avx", "fma", "avx2"]}
    assert cpu_identity("") == {"model": None, "native_bf16": None, "vector_flags": []}
    assert cpu_identity()["vector_flags"] or cpu_identity()["model"] is None   # this machine


def test_inspect_prints_the_recorded_cpu_and_survives_a_forged_one(tmp_path, capsys):
    from act_sim_node.cli import main

    cfg = SimConfig(task="transfer_cube", cameras=[], episode_length_steps=400)
    out = tmp_path / "ds"
    generate_demos(cfg, episodes=1, seed=5, out_dir=out, workers=1, progress=False)
    assert main(["inspect", str(out)]) == 0
    assert f"made on {cpu_identity()['model'] or 'an unnamed CPU'}" in capsys.readouterr().out
    manifest = json.loads((out / "manifest.json").read_text())
    for forged in ({"model": ["x"], "vector_flags": [1, 2]}, {"model": "y" * 10000, "vector_flags": "avx2"}):
        (out / "manifest.json").write_text(json.dumps({**manifest, "host": forged}))
        assert main(["inspect", str(out)]) == 0
        line = next(x for x in capsys.readouterr().out.splitlines() if "made on" in x)
        assert "flags unknown" in line and len(line) < 200
    # a manifest of another shape is one line, exit 2
    for forged in ({**manifest, "content_hash": 5}, {**manifest, "episodes": [7]}, [1, 2]):
        (out / "manifest.json").write_text(json.dumps(forged))
        assert main(["inspect", str(out)]) == 2
        err = capsys.readouterr().err
        assert "not an act-sim demos manifest" in err and err.strip().count("\n") == 0, err
