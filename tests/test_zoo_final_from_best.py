"""scripts/zoo_final_from_best.py on a real tiny run whose best validation is its last step:
the final it writes (a symlink to best's weights and a sidecar) is what `act-policy export` of
the run's own final writes, byte for byte in the weights; a run whose best is earlier, or a
final already there, is refused in one line and nothing is written."""
import hashlib
import importlib.util
import json
import subprocess
import sys

import pytest

from nodeproc import ROOT
from tiny_policy import TINY, tiny_dataset

SCRIPT = ROOT / "scripts/zoo_final_from_best.py"
spec = importlib.util.spec_from_file_location("zoo_final_from_best", SCRIPT)
zoo_final_from_best = importlib.util.module_from_spec(spec)
spec.loader.exec_module(zoo_final_from_best)


def sha(path):
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """A tiny run validated at steps 0, 1, 2 (seed fixed: its best is the last, step 2)."""
    from act_policy_node.core.config import load_config
    from act_policy_node.training.trainer import train

    tmp = tmp_path_factory.mktemp("final_from_best")
    cfg = load_config(ROOT / "config/policy/cpu.yaml", [*TINY, "split=original", "val_every_steps=1"],
                      variant="no_encoder", seed=0)
    train(cfg, tiny_dataset(tmp / "data"), tmp / "runs/zoo/tiny_s0", progress=False)
    return tmp


def export(run_dir, which, zoo):
    from act_policy_node.core.checkpoint import export_checkpoint

    cmd = f"act-policy export {run_dir}/{which} zoo/tiny_s0/{which} --dtype bfloat16"
    export_checkpoint(run_dir / which, zoo / "tiny_s0" / which, "bfloat16", ["act-sim demos x", cmd])


def test_final_from_best_is_what_exporting_the_final_writes(run):
    run_dir = run / "runs/zoo/tiny_s0"
    assert json.loads((run_dir / "best.json").read_text())["provenance"]["step"] == 2
    assert sha(run_dir / "best.safetensors") == sha(run_dir / "final.safetensors")   # the trainer's claim
    for which in ("best", "final"):
        export(run_dir, which, run / "exported")
    export(run_dir, "best", run / "zoo")
    out = subprocess.run([sys.executable, str(SCRIPT), "tiny_s0", "--zoo", str(run / "zoo")],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    made, real = run / "zoo/tiny_s0", run / "exported/tiny_s0"
    assert (made / "final.safetensors").is_symlink()
    assert (made / "final.safetensors").readlink().name == "best.safetensors"
    assert sha(made / "final.safetensors") == sha(real / "final.safetensors")
    written, exported = (json.loads((d / "final.json").read_text()) for d in (made, real))
    assert written["export"].pop("same_weights_as") == "best" and "(2 of 2)" in written["export"].pop("why")
    assert written == exported

    from act_policy_node.core.checkpoint import checkpoint_sha256, load_checkpoint
    assert load_checkpoint(made / "final").sha256 == checkpoint_sha256(made / "final")


def test_refusals_write_nothing(run, tmp_path):
    zoo = tmp_path / "zoo"
    export(run / "runs/zoo/tiny_s0", "best", zoo)
    sidecar = zoo / "tiny_s0/best.json"
    meta = json.loads(sidecar.read_text())
    meta["provenance"]["step"] = 1
    sidecar.write_text(json.dumps(meta))
    out = subprocess.run([sys.executable, str(SCRIPT), "tiny_s0", "--zoo", str(zoo)],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 2 and len(out.stderr.strip().splitlines()) == 1
    assert "best is from step 1 of 2" in out.stderr
    assert sorted(p.name for p in (zoo / "tiny_s0").iterdir()) == ["best.json", "best.safetensors"]
    (zoo / "tiny_s0/final.json").write_text("{}")
    with pytest.raises(ValueError, match="final.json already exists"):
        zoo_final_from_best.final_from_best(zoo / "tiny_s0")


def test_zoo_readme_counts_the_symlinked_final_once(run, tmp_path):
    spec = importlib.util.spec_from_file_location("zoo_readme", ROOT / "scripts/zoo_readme.py")
    zoo_readme = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(zoo_readme)
    zoo = tmp_path / "zoo"
    export(run / "runs/zoo/tiny_s0", "best", zoo)
    zoo_final_from_best.final_from_best(zoo / "tiny_s0")
    rows = {r["selection"]: r for r in zoo_readme.rows(zoo)}
    assert rows["final"]["same_weights_as"] == "best" and rows["best"]["same_weights_as"] is None
    assert rows["final"]["bytes"] == (zoo / "tiny_s0/final.json").stat().st_size
    assert rows["final"]["weights_sha256"] == rows["best"]["weights_sha256"]
