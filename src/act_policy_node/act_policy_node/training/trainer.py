"""Train ACT: AdamW, optional bf16 autocast, periodic / best / final checkpoints, resume.

Output directory layout (stems; each is `<stem>.safetensors` + `<stem>.json`):
    final                  weights after the last step
    best                   lowest validation criterion (L1 + beta*KL with the encoder, L1 without)
    step_<000000>          every `checkpoint_every_steps`
    last (+ last.state.*)  newest resumable state (optimizer, RNG, step); written with periodic
                           checkpoints, at the end and on Ctrl-C; its sidecar and state files
                           record the step and the weights' sha256, so a torn `last` (files of
                           different steps) is refused on resume instead of resumed
A non-finite training loss stops the run (NonFiniteLossError) before that step changes the
weights or writes anything.
    history.jsonl          one line per validation: step, train and validation losses
"""
from __future__ import annotations

import json
import signal
import sys
import time
from collections import deque
from pathlib import Path

import torch
from torch.utils.data import DataLoader, default_collate
from tqdm import tqdm

from ..core import checkpoint as ckpt
from ..core.config import RESUMABLE_FIELDS, PolicyConfig
from ..core.host import host_cpu
from ..core.model import ACT, count_parameters, loss_terms
from .dataset import (BatchPlan, ChunkDataset, EpisodeStore, PlanSampler, dataset_hash,
                      fixed_items, materialize, read_manifest, split_episodes)


SAMPLE_SEED_OFFSET = 7919  # latent-sampling generator seed = seed + this (distinct stream)


class NonFiniteLossError(ValueError):
    """The training loss became NaN or inf; the run stops without writing that step."""


def build_optimizer(model: ACT, cfg: PolicyConfig) -> torch.optim.AdamW:
    """AdamW with two groups: non-backbone parameters at lr, backbone at lr_backbone."""
    backbone = {id(p) for p in model.backbone_parameters()}
    rest = [p for p in model.parameters() if id(p) not in backbone and p.requires_grad]
    bb = [p for p in model.backbone_parameters() if p.requires_grad]
    return torch.optim.AdamW([{"params": rest, "lr": cfg.lr}, {"params": bb, "lr": cfg.lr_backbone}],
                             lr=cfg.lr, weight_decay=cfg.weight_decay)


def _check_resume_compatible(out_dir: Path, cfg: PolicyConfig, data_hash: str) -> None:
    meta = ckpt.read_sidecar(out_dir / "last")
    old = dict(meta["config"])
    new = cfg.to_dict()
    diff = [k for k in new if k not in RESUMABLE_FIELDS and old.get(k) != new[k]]
    if diff:
        raise ValueError(f"{out_dir} holds a run with a different config ({', '.join(diff)}); "
                         "use a new --out directory")
    if meta["provenance"].get("dataset_hash") != data_hash:
        raise ValueError(f"{out_dir} holds a run trained on different data; use a new --out")


def _batch_to(batch: dict, device) -> dict:
    return {k: (v.to(device, non_blocking=True) if isinstance(v, torch.Tensor) else v)
            for k, v in batch.items()}


class Trainer:
    """One training run of `cfg` on `data_dir`, written to `out_dir` (resumed if possible)."""

    def __init__(self, cfg: PolicyConfig, data_dir, out_dir, device: str = "cpu",
                 progress: bool = True):
        self.cfg, self.out_dir = cfg, Path(out_dir)
        self.device = torch.device(device)
        self.progress = progress
        self.data_dir = Path(data_dir)
        self.store = EpisodeStore(data_dir, cfg.camera_names)
        self.norm = self.store.norm_stats()
        self.dataset = ChunkDataset(self.store, self.norm, cfg)
        self.data_hash = dataset_hash(data_dir)
        # The task the demonstrations show, as their manifest names it (None for a folder
        # without one): recorded so that a checkpoint says which task it was trained for.
        task = (read_manifest(data_dir) or {}).get("task")
        self.data_task = task if isinstance(task, str) else None
        self.train_ids, self.val_ids = split_episodes(len(self.store), cfg.split,
                                                      cfg.split_seed, cfg.train_fraction)
        self.resuming = ckpt.train_state_exists(self.out_dir / "last")
        if self.resuming:
            _check_resume_compatible(self.out_dir, cfg, self.data_hash)
        elif self.out_dir.is_dir() and any(self.out_dir.glob("*.safetensors")):
            raise ValueError(f"{self.out_dir} already holds checkpoints but no resumable 'last'; "
                             "use a new --out directory")
        self.val_batches = materialize(
            self.dataset, fixed_items(self.val_ids, self.store.lengths,
                                      cfg.val_starts_per_episode, cfg.split_seed),
            cfg.batch_size) if self.val_ids else []

        if cfg.deterministic:
            torch.use_deterministic_algorithms(True, warn_only=True)
        torch.manual_seed(cfg.seed)
        self.model = ACT(cfg).to(self.device)
        self.optimizer = build_optimizer(self.model, cfg)
        self.sample_gen = torch.Generator(device=self.device)
        self.sample_gen.manual_seed(cfg.seed + SAMPLE_SEED_OFFSET)
        self.step, self.best_val = 0, None
        # The code that trains: taken once when this process starts (later edits to the
        # checkout must not relabel its checkpoints); a resumed run lists each session's.
        self.code_revisions: list[str] = []
        # Likewise the CPU (or GPU) of each session that trained it (host_cpu()).
        self.host_cpus: list[dict] = []
        self.last_train: dict = {}
        self.last_val: dict = {}
        if self.resuming:
            self._resume()
        self.code_revisions.append(ckpt.code_revision())
        self.host_cpus.append(host_cpu() if self.device.type == "cpu" else
                              {"model": torch.cuda.get_device_name(self.device)
                               if self.device.type == "cuda" else str(self.device)})

    # ------------------------------------------------------------------ state
    def _rng_state(self) -> dict:
        rng = {"torch_cpu": torch.get_rng_state(), "sample": self.sample_gen.get_state()}
        if self.device.type == "cuda":
            rng["torch_cuda"] = torch.cuda.get_rng_state(self.device)
        return rng

    def _resume(self) -> None:
        ckpt.verify_train_state(self.out_dir / "last")  # weights, sidecar, state: one step
        state = ckpt.read_weights(ckpt.checkpoint_paths(self.out_dir / "last")[0])
        ckpt.check_state_matches(self.model, state, str(self.out_dir / "last"))
        self.model.load_state_dict(state)
        scalars, rng = ckpt.load_train_state(self.out_dir / "last", self.optimizer)
        self.step, self.best_val = int(scalars["step"]), scalars.get("best_val")
        self.last_val = scalars.get("last_val", {})
        self.last_train = scalars.get("last_train", {})
        self.code_revisions = list(scalars.get("code_revisions", []))
        self.host_cpus = list(scalars.get("host_cpus", []))
        torch.set_rng_state(rng["torch_cpu"])
        self.sample_gen.set_state(rng["sample"].to(self.sample_gen.get_state().device))
        if "torch_cuda" in rng and self.device.type == "cuda":
            torch.cuda.set_rng_state(rng["torch_cuda"], self.device)

    def _provenance(self, extra: dict | None = None) -> dict:
        return {"dataset_hash": self.data_hash, "data_dir": str(self.data_dir),
                "task": self.data_task,
                "seed": self.cfg.seed, "step": self.step,
                "losses": {"train": self.last_train, "val": self.last_val},
                "best_val": self.best_val, "code_revision": self.code_revisions[-1],
                "code_revisions": self.code_revisions, "host_cpus": self.host_cpus,
                "torch_version": torch.__version__,
                "split": {"mode": self.cfg.split, "train_episodes": self.train_ids,
                          "val_episodes": self.val_ids}, **(extra or {})}

    def _save(self, stem: str, with_state: bool = False) -> None:
        """Write checkpoint `stem`; with its resume state, the sidecar and both state files
        also record the step and the weights file's sha256 (checked on resume)."""
        ckpt.save_checkpoint(self.out_dir / stem, self.model, self.norm, self._provenance(),
                             record_weights_sha256=with_state)
        if with_state:
            ckpt.save_train_state(self.out_dir / stem, self.optimizer,
                                  {"step": self.step, "best_val": self.best_val,
                                   "last_val": self.last_val, "last_train": self.last_train,
                                   "code_revisions": self.code_revisions,
                                   "host_cpus": self.host_cpus},
                                  self._rng_state())

    # ------------------------------------------------------------------ loops
    def _autocast(self):
        return torch.autocast(device_type=self.device.type, dtype=torch.bfloat16,
                              enabled=self.cfg.bf16_autocast)

    @torch.no_grad()
    def validate(self) -> dict:
        """Mean losses on the fixed validation items, eval mode, fixed latent sampling."""
        self.model.eval()
        gen = torch.Generator(device=self.device).manual_seed(0)
        sums, n = {}, 0
        for b in self.val_batches:
            b = _batch_to(b, self.device)
            with self._autocast():
                a_hat, mu, logvar = self.model(b["qpos"], b["image"], b["action"], b["is_pad"],
                                               generator=gen)
            terms = loss_terms(self.cfg, a_hat, b["action"], b["is_pad"], mu, logvar)
            bs = b["qpos"].shape[0]
            for k, v in terms.items():
                sums[k] = sums.get(k, 0.0) + float(v) * bs
            n += bs
        self.model.train()
        out = {k: v / n for k, v in sums.items()}
        # The paper's selection criterion: L1 + beta * KL with the encoder, L1 alone without.
        out["criterion"] = out["l1"] + (self.cfg.beta * out["kl"] if "kl" in out else 0.0)
        return out

    def _validate_and_keep_best(self) -> None:
        self.last_val = self.validate()
        if self.best_val is None or self.last_val["criterion"] < self.best_val:
            self.best_val = self.last_val["criterion"]
            self._save("best")
        with open(self.out_dir / "history.jsonl", "a") as f:
            f.write(json.dumps({"step": self.step, "train": self.last_train,
                                "val": self.last_val}) + "\n")

    def train_step(self, batch: dict) -> dict:
        b = _batch_to(batch, self.device)
        with self._autocast():
            a_hat, mu, logvar = self.model(b["qpos"], b["image"], b["action"], b["is_pad"],
                                           generator=self.sample_gen)
        terms = loss_terms(self.cfg, a_hat, b["action"], b["is_pad"], mu, logvar)
        if not torch.isfinite(terms["loss"]):  # before backward: the weights stay untouched
            shown = ", ".join(f"{k} {float(v.detach()):.4g}" for k, v in terms.items())
            raise NonFiniteLossError(f"non-finite training loss at step {self.step} ({shown}); "
                                     f"training stopped, nothing written from this step")
        self.optimizer.zero_grad(set_to_none=True)
        terms["loss"].backward()
        self.optimizer.step()
        return {k: float(v.detach()) for k, v in terms.items()}

    def run(self) -> dict:
        """Train to cfg.steps; returns a summary (steps, seconds, losses, checkpoints)."""
        cfg = self.cfg
        self.out_dir.mkdir(parents=True, exist_ok=True)
        self.model.train()
        plan = BatchPlan(self.train_ids, self.store.lengths, cfg.batch_size, cfg.seed)
        loader = DataLoader(self.dataset, batch_sampler=PlanSampler(plan, self.step, cfg.steps),
                            num_workers=cfg.num_workers, collate_fn=default_collate,
                            # Its own generator: creating the iterator must not draw from the
                            # global RNG (dropout), or a resumed run would diverge.
                            generator=torch.Generator().manual_seed(cfg.seed))
        interrupted = []
        old_handler = None
        try:
            old_handler = signal.signal(signal.SIGINT, lambda *_: interrupted.append(1))
        except ValueError:  # not in the main thread
            pass
        recent: deque = deque(maxlen=50)
        times: deque = deque(maxlen=20)
        t_start = time.perf_counter()
        start_step = self.step
        if cfg.bf16_autocast and self.device.type == "cpu" and self.host_cpus[-1].get("native_bf16") is False:
            print(f"act-policy train: note: bf16 autocast on a CPU without native bf16 "
                  f"({self.host_cpus[-1]['model']}: no amx_bf16 / avx512_bf16): steps run about 2x "
                  f"slower than float32 here, and the results may differ from an AMX machine's "
                  f"in the last bits (docs/results/policy_train_step_time.md)", file=sys.stderr)
        if not self.resuming:
            # A resumable 'last' from step 0 on: a run killed before its first periodic
            # checkpoint (SIGKILL, a session's end, a crash) continues on rerun instead of
            # leaving a folder the next start must refuse. Saving draws no random numbers.
            self._save("last", with_state=True)
        bar = tqdm(total=cfg.steps, initial=self.step, disable=not self.progress,
                   desc=f"train {cfg.variant}", dynamic_ncols=True)
        try:
            for batch in loader:
                if self.val_batches and cfg.val_every_steps and self.step % cfg.val_every_steps == 0:
                    self._validate_and_keep_best()
                t0 = time.perf_counter()
                recent.append(self.train_step(batch))
                times.append(time.perf_counter() - t0)
                self.step += 1
                self.last_train = {k: sum(r[k] for r in recent) / len(recent) for k in recent[0]}
                shown = {k: f"{v:.4f}" for k, v in self.last_train.items() if k != "kl_penalized"}
                bar.set_postfix(**shown, sps=f"{len(times) / sum(times):.2f}")
                bar.update(1)
                if cfg.checkpoint_every_steps and self.step % cfg.checkpoint_every_steps == 0:
                    self._save(f"step_{self.step:06d}")
                    self._save("last", with_state=True)
                if interrupted:
                    self._save("last", with_state=True)
                    raise KeyboardInterrupt
        finally:
            bar.close()
            if old_handler is not None:
                signal.signal(signal.SIGINT, old_handler)
        if self.val_batches:
            self._validate_and_keep_best()
        self._save("final")
        self._save("last", with_state=True)
        elapsed = time.perf_counter() - t_start
        return {"out_dir": str(self.out_dir), "step": self.step,
                "steps_run": self.step - start_step, "seconds": elapsed,
                "train": self.last_train, "val": self.last_val, "best_val": self.best_val,
                "parameters": count_parameters(self.model), "resumed": self.resuming}


def train(cfg: PolicyConfig, data_dir, out_dir, device: str = "cpu", progress: bool = True):
    """Convenience wrapper: Trainer(...).run()."""
    return Trainer(cfg, data_dir, out_dir, device=device, progress=progress).run()
