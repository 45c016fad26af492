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


def test_validation_criterion_by_step_skips_unreadable_lines(tmp_path):
    rows = [{"step": 0, "val": {"criterion": 2.5}}, {"step": 200, "val": {"criterion": 1.25}}]
    (tmp_path / "history.jsonl").write_text("\n".join(map(json.dumps, rows)) + "\nnot json\n{}\n")
    assert learning_curve.validation_by_step(tmp_path) == {0: 2.5, 200: 1.25}
    assert learning_curve.validation_by_step(tmp_path / "absent") == {}
