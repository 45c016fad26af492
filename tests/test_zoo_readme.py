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
