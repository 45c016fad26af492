"""scripts/zoo_readme.py on a real (tiny) exported zoo: one row per best/final checkpoint with
its sha256 and reproduce commands, and an "Evaluated" section already in the README kept when
no --results names its experiment (its bags are not in the repository)."""
import hashlib
import importlib.util

from nodeproc import ROOT
from tiny_policy import train_tiny

spec = importlib.util.spec_from_file_location("zoo_readme", ROOT / "scripts/zoo_readme.py")
zoo_readme = importlib.util.module_from_spec(spec)
spec.loader.exec_module(zoo_readme)


def test_rows_for_best_and_final_and_an_evaluated_section_is_kept(tmp_path):
    from act_policy_node.core.checkpoint import export_checkpoint

    final = train_tiny(tmp_path / "runs")
    zoo = tmp_path / "zoo"
    demos = "act-sim demos --task insertion --episodes 50 --seed 0 --out data/insertion_50"
    for which in ("final", "best"):
        src = final.parent / which if (final.parent / f"{which}.json").is_file() else final
        export_checkpoint(src, zoo / "cpu_insertion_encoder_s0" / which, reproduce=[demos, f"export {which}"])
    kept = ["## Evaluated: `older_experiment` (transfer_cube)", "", "| arm | seed | success |", "|---|---|---|",
            "| a | 0 | 50% |", ""]
    (zoo / "README.md").write_text("# old\n\n## Reproduce\n\nstale\n\n" + "\n".join(kept) + "\n")
    assert zoo_readme.main(["--zoo", str(zoo)]) == 0
    text = (zoo / "README.md").read_text()
    assert text.endswith("\n") and "stale" not in text
    for which in ("best", "final"):
        weights = zoo / "cpu_insertion_encoder_s0" / f"{which}.safetensors"
        assert hashlib.sha256(weights.read_bytes()).hexdigest() in text
        assert f"export {which}" in text
        assert f"| `{weights.with_suffix('')}` | insertion | encoder | 0 |" in text   # its table row
    assert text.index("## Reproduce") < text.index("\n".join(kept))        # kept as it was, at the end
    assert zoo_readme.main(["--zoo", str(zoo)]) == 0
    assert (zoo / "README.md").read_text() == text                          # idempotent


def test_a_new_run_replaces_every_checkpoint_of_its_name_and_the_readme_keeps_their_identity(tmp_path):
    """scripts/zoo_new_run.py (train_zoo.sh NEW_RUN=1): the committed best and final go together,
    their sha256 stay in replaced.json and in the README's "Replaced by a new run" table."""
    import json
    import subprocess
    import sys

    from act_policy_node.core.checkpoint import checkpoint_sha256, export_checkpoint

    zoo = tmp_path / "zoo"
    old_run = train_tiny(tmp_path / "old").parent
    folder = zoo / "cpu_encoder_s0"
    for which in ("best", "final"):
        src = old_run / which if (old_run / f"{which}.json").is_file() else old_run / "final"
        export_checkpoint(src, folder / which, reproduce=["act-sim demos --task transfer_cube", f"old {which}"])
    old = {w: checkpoint_sha256(folder / w) for w in ("best", "final")}
    old_weights = {w: hashlib.sha256((folder / f"{w}.safetensors").read_bytes()).hexdigest() for w in old}
    script = str(ROOT / "scripts/zoo_new_run.py")
    done = subprocess.run([sys.executable, script, str(folder), "--why", "re-trained elsewhere"],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert not list(folder.glob("*.safetensors")) and not list(folder.glob("b*.json"))
    log = json.loads((folder / "replaced.json").read_text())
    assert {r["selection"]: r["sha256"] for r in log} == old
    assert {r["selection"]: r["weights_sha256"] for r in log} == old_weights
    assert all(r["why"] == "re-trained elsewhere" and r["host_cpus"] for r in log)
    again = subprocess.run([sys.executable, script, str(folder), "--why", "x"],
                           capture_output=True, text=True, timeout=120)
    assert again.returncode == 2 and again.stderr.count("\n") == 1 and "no best.json" in again.stderr

    new_run = train_tiny(tmp_path / "new", seed=1).parent
    export_checkpoint(new_run / "final", folder / "final", reproduce=["act-sim demos --task transfer_cube", "new"])
    assert zoo_readme.main(["--zoo", str(zoo)]) == 0
    text = (zoo / "README.md").read_text()
    replaced = text[text.index("## Replaced by a new run"):]
    for which, sha in old.items():
        assert f"| `zoo/cpu_encoder_s0/{which}` |" in replaced and f"`{sha[:12]}`" in replaced
    assert "re-trained elsewhere" in replaced
    row = next(line for line in text.splitlines() if line.startswith(f"| `{folder / 'final'}` |"))
    model = json.loads((folder / "final.json").read_text())["provenance"]["host_cpus"][0]["model"]
    assert row.endswith(f"| {zoo_readme.cpu_kind([{'model': model, 'native_bf16': True}], False)} |")
