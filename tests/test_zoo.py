"""The committed model zoo (zoo/<name>/best and /final): every checkpoint loads, is what its
folder name says (task, variant, training seed, cpu preset), carries its provenance and
reproducing commands, and is listed in zoo/README.md with its harness sha256 and the full
sha256 of its weights file; the experiments that use the zoo name only checkpoints that are
committed or still to be trained by scripts/train_zoo.sh."""
import hashlib
import re

import pytest
import torch
import yaml
from safetensors.torch import load_file

from act_policy_node.core.checkpoint import checkpoint_sha256, load_checkpoint
from act_policy_node.core.config import load_config
from nodeproc import ROOT

ZOO = ROOT / "zoo"
CHECKPOINTS = sorted(p.with_suffix("") for which in ("best", "final") for p in ZOO.glob(f"*/{which}.json"))
NAME = re.compile(r"^cpu_(?:(insertion)_)?(encoder|no_encoder)_s(\d+)$")   # scripts/train_zoo.sh


def test_the_zoo_is_committed():
    assert CHECKPOINTS, "no zoo/<name>/best checkpoints"
    assert all(NAME.match(p.parent.name) for p in CHECKPOINTS), CHECKPOINTS


@pytest.mark.parametrize("stem", CHECKPOINTS, ids=[f"{p.parent.name}/{p.name}" for p in CHECKPOINTS])
def test_zoo_checkpoint_is_what_its_name_says(stem):
    task, variant, seed = NAME.match(stem.parent.name).groups()
    task = task or "transfer_cube"
    loaded = load_checkpoint(stem)
    preset = load_config(ROOT / "config/policy/cpu.yaml", [], variant=variant, seed=int(seed))
    assert loaded.config == preset.replace(steps=loaded.config.steps)   # cpu preset as shipped
    prov, export = loaded.meta["provenance"], loaded.meta["export"]
    assert prov["seed"] == int(seed) and re.fullmatch(r"[0-9a-f]{40}", prov["code_revision"])
    assert 0 < prov["step"] <= loaded.config.steps
    weights = stem.with_suffix(".safetensors")
    if stem.name == "final":
        assert prov["step"] == loaded.config.steps
    if weights.is_symlink():   # scripts/zoo_final_from_best.py: only a final whose best is its last step
        assert stem.name == "final" and str(weights.readlink()) == "best.safetensors"
        assert export["same_weights_as"] == "best"
        assert load_checkpoint(stem.with_name("best")).meta["provenance"]["step"] == loaded.config.steps
    assert export["weights_dtype"] == "bfloat16" and len(export["reproduce"]) == 3
    assert f"--variant {variant}" in export["reproduce"][1] and f"--seed {seed}" in export["reproduce"][1]
    assert f"--task {task} " in export["reproduce"][0] and prov.get("task", task) == task
    assert export["reproduce"][2].startswith(f"act-policy export runs/zoo/{stem.parent.name}/{stem.name} ")
    params = {n for n, _ in loaded.model.named_parameters()}
    stored = load_file(str(stem.with_suffix(".safetensors")))
    assert all(stored[n].dtype == torch.bfloat16 for n in params)
    readme = (ZOO / "README.md").read_text()
    assert f"`{checkpoint_sha256(stem)[:12]}`" in readme
    weights_sha256 = hashlib.sha256(stem.with_suffix(".safetensors").read_bytes()).hexdigest()
    assert f"| `zoo/{stem.parent.name}/{stem.name}.safetensors` | `{weights_sha256}` |" in readme


def test_zoo_experiments_name_zoo_checkpoints():
    for name in ("encoder_ablation_cpu", "encoder_ablation_cpu_ensemble", "encoder_ablation_demo",
                 "insertion_ablation_cpu", "insertion_ablation_cpu_ensemble",
                 "encoder_ablation_cpu_final", "encoder_ablation_cpu_ensemble_final",
                 "insertion_ablation_cpu_final", "insertion_ablation_cpu_ensemble_final"):
        exp = yaml.safe_load((ROOT / f"config/experiments/{name}.yaml").read_text())
        stems = [s for arm in exp["arms"] for s in arm["checkpoints"].values()]
        assert len(stems) == 6 and all(NAME.match(s.split("/")[1]) for s in stems), stems
        tasks = {NAME.match(s.split("/")[1]).group(1) or "transfer_cube" for s in stems}
        assert tasks == {exp["task"]}, (name, tasks)
        selection = {s.split("/")[2] for s in stems}
        assert selection == {"final" if name.endswith("_final") else "best"}, (name, selection)
        committed = {str(p.relative_to(ROOT)) for p in CHECKPOINTS
                     if p.name in selection and (NAME.match(p.parent.name).group(1) or "transfer_cube") == exp["task"]}
        assert committed <= set(stems)
