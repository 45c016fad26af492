"""scripts/learning_curve.py: which checkpoints of a run it evaluates, in which order, and the
validation criterion it reads beside them (the rollouts themselves are the in-process twin of
the ROS path, checked in test_determinism.py)."""
import importlib.util
import json

from nodeproc import ROOT

spec = importlib.util.spec_from_file_location("learning_curve", ROOT / "scripts/learning_curve.py")
learning_curve = importlib.util.module_from_spec(spec)
spec.loader.exec_module(learning_curve)


def _stem(folder, name, sidecar=True):
    (folder / f"{name}.safetensors").write_bytes(b"w")
    if sidecar:
        (folder / f"{name}.json").write_text("{}")


def test_periodic_checkpoints_by_step_then_best_and_final(tmp_path):
    for name in ("step_010000", "step_002000", "final", "best", "last"):
        _stem(tmp_path, name)
    _stem(tmp_path, "step_004000", sidecar=False)          # torn: no sidecar, skipped
    (tmp_path / "last.state.safetensors").write_bytes(b"s")  # resume state, not a checkpoint
    found = [(label, step) for label, step, _ in learning_curve.checkpoint_stems(tmp_path)]
    assert found == [("step_002000", 2000), ("step_010000", 10000), ("best", None), ("final", None)]
    only = [label for label, _, _ in learning_curve.checkpoint_stems(tmp_path, include_periodic=False)]
    assert only == ["best", "final"]
    every = [label for label, _, _ in learning_curve.checkpoint_stems(tmp_path, every_steps=5000)]
    assert every == ["step_010000", "best", "final"]


def test_validation_criterion_by_step_skips_unreadable_lines(tmp_path):
    rows = [{"step": 0, "val": {"criterion": 2.5}}, {"step": 200, "val": {"criterion": 1.25}}]
    (tmp_path / "history.jsonl").write_text("\n".join(map(json.dumps, rows)) + "\nnot json\n{}\n")
    assert learning_curve.validation_by_step(tmp_path) == {0: 2.5, 200: 1.25}
    assert learning_curve.validation_by_step(tmp_path / "absent") == {}


def test_a_run_rolled_out_with_images_every_5th_step_scores_as_with_every_step(tmp_path, capsys):
    """Real rollouts (tiny ACT, real MuJoCo): chunked execution queries every 5 steps, so images
    rendered only there give the same points; a period the queries would not land on is refused
    with one line, before any episode."""
    from tiny_policy import H, W, train_tiny

    final = train_tiny(tmp_path)
    (tmp_path / "sim.yaml").write_text(f"cameras: [top]\nimage_height_px: {H}\nimage_width_px: {W}\n")
    common = [str(final.parent), "--task", "transfer_cube", "--poses", str(ROOT / "config/poses/transfer_cube_50.yaml"),
              "--n-poses", "2", "--execution", "chunked", "--sim-config", str(tmp_path / "sim.yaml"),
              "--steps", "30", "--only", "best_final"]
    records = {}
    for period in (1, 5):
        out = tmp_path / f"curve_p{period}"
        assert learning_curve.main(common + ["--image-period", str(period), "--out", str(out)]) == 0
        records[period] = json.loads(out.with_name(out.name + ".json").read_text())
        assert out.with_name(out.name + ".png").is_file()
    assert [p["label"] for p in records[1]["points"]] == ["final"]
    assert records[1]["points"] == records[5]["points"]
    assert records[5]["sim_config"]["image_period_steps"] == 5
    assert "image_period_steps" not in records[1]["sim_config"]
    capsys.readouterr()
    assert learning_curve.main(common + ["--image-period", "3", "--out", str(tmp_path / "bad")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "image_period_steps=3: this policy queries every 5 step" in err[0]
    assert not (tmp_path / "bad.json").exists()
