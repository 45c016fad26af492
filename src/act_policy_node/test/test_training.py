"""Training: the loss falls, runs repeat exactly, resumption equals an uninterrupted run."""
import json

import pytest
import torch
from policy_test_utils import write_dataset
from safetensors.torch import load_file
from torch.utils.data import default_collate

from act_policy_node.core.checkpoint import load_checkpoint
from act_policy_node.training.dataset import BatchPlan
from act_policy_node.core.host import host_cpu
from act_policy_node.training.trainer import Trainer


def _weights(path):
    return load_file(str(path))


def test_cpu_preset_loss_falls(tmp_path, tiny_cfg):
    data = write_dataset(tmp_path / "data", n_episodes=4, steps=20)
    cfg = tiny_cfg.replace(steps=30, batch_size=8, split="all")
    tr = Trainer(cfg, data, tmp_path / "run", progress=False)
    tr.model.train()
    plan = BatchPlan(tr.train_ids, tr.store.lengths, cfg.batch_size, cfg.seed)
    losses = [tr.train_step(default_collate([tr.dataset[k] for k in plan.batch(s)]))
              for s in range(cfg.steps)]

    def window(key, part):
        return sum(x[key] for x in part) / len(part)

    assert window("loss", losses[-5:]) < 0.5 * window("loss", losses[:5])
    assert window("l1", losses[-5:]) < 0.85 * window("l1", losses[:5])


def test_run_writes_checkpoints_and_best_by_the_paper_criterion(tiny_data, tmp_path, tiny_cfg):
    cfg = tiny_cfg.replace(steps=4, checkpoint_every_steps=2, val_every_steps=2)
    summary = Trainer(cfg, tiny_data, tmp_path / "run", progress=False).run()
    names = {p.name for p in (tmp_path / "run").iterdir()}
    assert {"final.safetensors", "final.json", "best.safetensors", "last.state.json",
            "step_000002.safetensors", "step_000004.json", "history.jsonl"} <= names
    hist = [json.loads(line) for line in (tmp_path / "run/history.jsonl").read_text().splitlines()]
    assert [h["step"] for h in hist] == [0, 2, 4]
    crit = [h["val"]["l1"] + cfg.beta * h["val"]["kl"] for h in hist]
    assert summary["best_val"] == pytest.approx(min(crit))
    best = load_checkpoint(tmp_path / "run/best")
    prov = best.meta["provenance"]
    assert prov["dataset_hash"] == "ab" * 32 and prov["seed"] == cfg.seed and prov["task"] == "test"
    assert prov["step"] == [h["step"] for h in hist][crit.index(min(crit))]
    assert prov["split"]["val_episodes"] and "code_revision" in prov
    assert len(prov["host_cpus"]) == 1 and "torch_cpu_capability" in prov["host_cpus"][0]


@pytest.mark.parametrize("variant", ["encoder", "noise"])
def test_same_seed_repeats_and_resume_matches(tiny_data, tmp_path, tiny_cfg, variant):
    cfg = tiny_cfg.replace(variant=variant, steps=4, val_every_steps=2)
    Trainer(cfg, tiny_data, tmp_path / "a", progress=False).run()
    Trainer(cfg, tiny_data, tmp_path / "b", progress=False).run()
    Trainer(cfg.replace(steps=2), tiny_data, tmp_path / "c", progress=False).run()
    resumed = Trainer(cfg, tiny_data, tmp_path / "c", progress=False)
    assert resumed.resuming and resumed.step == 2
    resumed.run()
    a, b, c = (_weights(tmp_path / d / "final.safetensors") for d in "abc")
    assert all(torch.equal(a[k], b[k]) for k in a), "same seed must give the same weights"
    assert all(torch.equal(a[k], c[k]) for k in a), "resume must equal an uninterrupted run"
    other = Trainer(cfg.replace(seed=1), tiny_data, tmp_path / "d", progress=False)
    other.run()
    d = _weights(tmp_path / "d/final.safetensors")
    assert not all(torch.equal(a[k], d[k]) for k in a)


def test_resume_refuses_a_different_config(tiny_data, tmp_path, tiny_cfg):
    Trainer(tiny_cfg.replace(steps=1), tiny_data, tmp_path / "a", progress=False).run()
    with pytest.raises(ValueError, match="different config.*beta"):
        Trainer(tiny_cfg.replace(beta=0.0), tiny_data, tmp_path / "a", progress=False)


def test_worker_processes_do_not_change_the_run(tiny_data, tmp_path, tiny_cfg):
    cfg = tiny_cfg.replace(steps=2, val_every_steps=0)
    Trainer(cfg, tiny_data, tmp_path / "w0", progress=False).run()
    Trainer(cfg.replace(num_workers=1), tiny_data, tmp_path / "w1", progress=False).run()
    a, b = (_weights(tmp_path / d / "final.safetensors") for d in ("w0", "w1"))
    assert all(torch.equal(a[k], b[k]) for k in a)


def test_a_dirty_checkout_is_recorded_with_the_one_spelling(tmp_path, monkeypatch):
    """Checkpoints record `<sha>-dirty` (act_sim_node.core.provenance's spelling, as the
    runner and demos) when tracked files are modified; a clean checkout as the bare sha."""
    import re
    import subprocess

    from act_policy_node.core.checkpoint import code_revision

    repo = tmp_path / "repo"
    repo.mkdir()
    git = ["git", "-c", "user.name=t", "-c", "user.email=t@t", "-C", str(repo)]
    subprocess.run([*git, "init", "-q"], check=True)
    (repo / "f.txt").write_text("a")
    subprocess.run([*git, "add", "f.txt"], check=True)
    subprocess.run([*git, "commit", "-qm", "x"], check=True)
    monkeypatch.setenv("ACT_HARNESS_ROOT", str(repo))
    clean = code_revision()
    assert re.fullmatch(r"[0-9a-f]{40}", clean)
    (repo / "f.txt").write_text("b")
    assert code_revision() == clean + "-dirty"


def test_host_cpu_reads_native_bf16_from_the_cpu_flags():
    amx = "processor\t: 0\nmodel name\t: Xeon A\nflags\t\t: fpu avx2 avx512f amx_bf16 amx_tile\n"
    plain = "processor\t: 0\nmodel name\t: Xeon B\nflags\t\t: fpu avx2 avx512f avx512bw\n"
    assert host_cpu(amx)["native_bf16"] is True and host_cpu(amx)["model"] == "Xeon A"
    assert host_cpu(plain)["native_bf16"] is False
    assert host_cpu("")["native_bf16"] is None and host_cpu("")["model"] is None
    assert host_cpu()["torch_cpu_capability"]        # this machine: read from /proc/cpuinfo


def test_a_run_that_dies_before_its_first_checkpoint_resumes(tiny_data, tmp_path, tiny_cfg):
    """A fresh run is resumable from step 0: one that stops before its first periodic
    checkpoint (here a step that raises, as a killed process would stop) continues on the next
    start and ends with the weights of an uninterrupted run."""
    cfg = tiny_cfg.replace(steps=4, val_every_steps=2, checkpoint_every_steps=1000)
    Trainer(cfg, tiny_data, tmp_path / "whole", progress=False).run()
    dying = Trainer(cfg, tiny_data, tmp_path / "cut", progress=False)
    real_step, calls = dying.train_step, []

    def step_then_die(batch):
        calls.append(1)
        if len(calls) == 3:
            raise RuntimeError("killed")
        return real_step(batch)

    dying.train_step = step_then_die
    with pytest.raises(RuntimeError, match="killed"):
        dying.run()
    assert not (tmp_path / "cut/final.safetensors").exists()
    resumed = Trainer(cfg, tiny_data, tmp_path / "cut", progress=False)
    assert resumed.resuming and resumed.step == 0
    resumed.run()
    a, c = (_weights(tmp_path / d / "final.safetensors") for d in ("whole", "cut"))
    assert all(torch.equal(a[k], c[k]) for k in a), "resume from step 0 must equal a fresh run"
