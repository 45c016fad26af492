"""Latent probes: what does ACT's CVAE latent carry?

A probe set is a list of batches, each a dict with normalized `qpos` (B, S), `image`
(B, C, 3, H, W), `action` (B, K, A), `is_pad` (B, K) bool, and optionally `episode` (B,) and
`planted_choice` (B,) (-1 = unknown). The model needs `decode(qpos, images, z)` and, for
posterior probes, `encode(qpos, actions, is_pad) -> (mu, logvar)`.

Definitions (paper):
- active units: dims whose posterior-mean variance across inputs exceeds 0.01;
- KL: KL(q(z|x) || N(0, I)) summed over dims, averaged over inputs, in nats;
- E = mean absolute error of normalized actions over non-padded entries;
  z-advantage = (E_zero - E_sample) / E_zero * 100 with the same decoder, the same batches,
  dropout off (eval mode) and posterior samples drawn from a fixed-seed generator;
- shuffle test: the same samples permuted between chunks (a derangement), decoded again;
- planted choice: logistic regression of the coin flip from posterior means, held out by
  episode (k-fold over episodes).
"""
from __future__ import annotations

import numpy as np
import torch

ACTIVE_UNIT_THRESHOLD = 0.01


def active_units(mu, threshold: float = ACTIVE_UNIT_THRESHOLD) -> tuple[int, list]:
    """mu (N, D) posterior means -> (count of dims with variance > threshold, variances)."""
    var = torch.as_tensor(mu, dtype=torch.float64).var(0, unbiased=False)
    return int((var > threshold).sum()), [float(v) for v in var]


def mean_kl_nats(mu, logvar) -> float:
    """KL to N(0, I) summed over dims, averaged over inputs (nats)."""
    mu, logvar = (torch.as_tensor(t, dtype=torch.float64) for t in (mu, logvar))
    return float((-0.5 * (1 + logvar - mu.pow(2) - logvar.exp())).sum(1).mean())


def relative_advantage(e_ref: float, e_other: float) -> float:
    """(e_ref - e_other) / e_ref * 100 (percent); positive when `other` is better."""
    return float((e_ref - e_other) / e_ref * 100.0) if e_ref > 0 else 0.0


def _derangement(n: int, gen: torch.Generator) -> torch.Tensor:
    """Index map src with src[i] != i (for n > 1): a random cyclic shift of a permutation."""
    perm = torch.randperm(n, generator=gen)
    src = torch.empty(n, dtype=torch.long)
    src[perm] = perm.roll(-1)
    return src


class _MAE:
    def __init__(self):
        self.abs_sum, self.count = 0.0, 0

    def add(self, a_hat, action, is_pad):
        valid = (~is_pad).unsqueeze(-1).to(a_hat.dtype)
        self.abs_sum += float(((a_hat - action).abs() * valid).sum())
        self.count += int(valid.sum()) * a_hat.shape[-1]

    @property
    def value(self) -> float:
        return self.abs_sum / max(self.count, 1)


@torch.no_grad()
def reconstruction_probe(model, batches: list, seed: int = 0, use_posterior: bool | None = None):
    """E_zero, E_sample, E_shuffle and the posterior statistics on a probe set.

    With a posterior (encoder variant), samples are mu + sigma * eps; without one, z ~ N(0, I)
    (prior samples), and posterior entries are None. Everything runs in eval mode.
    """
    was_training = getattr(model, "training", False)
    if hasattr(model, "eval"):
        model.eval()
    if use_posterior is None:
        use_posterior = bool(getattr(model, "has_encoder", True))
    gen = torch.Generator().manual_seed(seed)
    latent_dim = model.cfg.latent_dim
    mus, logvars, samples = [], [], []
    for b in batches:
        n = b["qpos"].shape[0]
        if use_posterior:
            mu, logvar = model.encode(b["qpos"], b["action"], b["is_pad"])
            mu, logvar = mu.float(), logvar.float()
            eps = torch.randn(mu.shape, generator=gen).to(mu.device)  # CPU stream: any device
            samples.append(mu + (0.5 * logvar).exp() * eps)
            mus.append(mu.cpu())
            logvars.append(logvar.cpu())
        else:
            samples.append(torch.randn((n, latent_dim), generator=gen).to(b["qpos"].device))
    z_all = torch.cat(samples)
    z_shuffled = z_all[_derangement(len(z_all), gen).to(z_all.device)]
    errs = {"zero": _MAE(), "sample": _MAE(), "shuffle": _MAE()}
    offset = 0
    for b in batches:
        n = b["qpos"].shape[0]
        zs = {"zero": torch.zeros(n, latent_dim, device=z_all.device), "sample": z_all[offset:offset + n],
              "shuffle": z_shuffled[offset:offset + n]}
        offset += n
        for key, z in zs.items():
            errs[key].add(model.decode(b["qpos"], b["image"], z).float(), b["action"], b["is_pad"])
    if was_training and hasattr(model, "train"):
        model.train()
    e = {k: v.value for k, v in errs.items()}
    out = {
        "n_inputs": int(len(z_all)),
        "z_source": "posterior" if use_posterior else "prior",
        "mae_zero": e["zero"], "mae_sample": e["sample"], "mae_shuffle": e["shuffle"],
        "z_advantage_pct": relative_advantage(e["zero"], e["sample"]),
        "shuffle_advantage_pct": relative_advantage(e["zero"], e["shuffle"]),
        "mu": torch.cat(mus) if mus else None,
        "logvar": torch.cat(logvars) if logvars else None,
    }
    return out


# ----------------------------------------------------------------------------- logistic probe
def fit_logistic(x: np.ndarray, y: np.ndarray, l2: float = 1e-2, iters: int = 50):
    """L2-regularized logistic regression by Newton's method. x (N, F), y (N,) in {0, 1}.
    Returns (w (F,), b). The bias is not regularized."""
    n, f = x.shape
    xa = np.hstack([x, np.ones((n, 1))])
    w = np.zeros(f + 1)
    reg = np.full(f + 1, l2)
    reg[-1] = 0.0
    for _ in range(iters):
        p = 1.0 / (1.0 + np.exp(-np.clip(xa @ w, -30, 30)))
        grad = xa.T @ (p - y) / n + reg * w
        hess = (xa * (p * (1 - p))[:, None]).T @ xa / n + np.diag(reg) + 1e-9 * np.eye(f + 1)
        step = np.linalg.solve(hess, grad)
        w -= step
        if np.max(np.abs(step)) < 1e-8:
            break
    return w[:-1], float(w[-1])


def choice_probe(features, choices, episodes, folds: int = 5, seed: int = 0) -> dict:
    """Held-out-by-episode accuracy of predicting the planted coin flip from features.

    features (N, F), choices (N,) in {0, 1} (one value per episode), episodes (N,) ids.
    Episodes are dealt into k = min(folds, episodes of the rarer choice) folds, each choice
    separately in a seeded order (so every training part holds both choices); each fold is
    predicted by a classifier trained on the others, with features standardized by the
    training part's statistics. Needs >= 2 episodes of each choice.
    """
    x = np.asarray(features, np.float64)
    y = np.asarray(choices, np.int64)
    ep = np.asarray(episodes)
    uniq = np.unique(ep)
    label = {e: int(y[ep == e][0]) for e in uniq}
    per_class = [[e for e in uniq if label[e] == c] for c in (0, 1)]
    k = int(min(folds, *(len(c) for c in per_class)))
    if k < 2:
        return {"accuracy": None, "chance": None, "folds": k, "n_episodes": int(len(uniq)),
                "note": "needs >= 2 episodes of each choice"}
    rng = np.random.default_rng(seed)
    fold_of = {}
    for members in per_class:
        for i, e in enumerate(rng.permutation(members)):
            fold_of[e] = i % k
    fold = np.array([fold_of[e] for e in ep])
    correct = 0
    for i in range(k):
        tr, te = fold != i, fold == i
        mean, std = x[tr].mean(0), x[tr].std(0) + 1e-8
        w, b = fit_logistic((x[tr] - mean) / std, y[tr])
        pred = (((x[te] - mean) / std) @ w + b > 0).astype(np.int64)
        correct += int((pred == y[te]).sum())
    p1 = float(y.mean())
    return {"accuracy": correct / len(y), "chance": max(p1, 1 - p1), "folds": k,
            "n_inputs": int(len(y)), "n_episodes": int(len(uniq))}


def run_probes(model, batches: list, seed: int = 0) -> dict:
    """All probes on one probe set -> JSON-ready dict (see module docstring)."""
    rec = reconstruction_probe(model, batches, seed=seed)
    mu, logvar = rec.pop("mu"), rec.pop("logvar")
    out = {"variant": model.cfg.variant, **rec,
           "active_units": None, "latent_dim": model.cfg.latent_dim, "kl_nats": None,
           "posterior_mean_variance": None, "planted_choice": None}
    if mu is not None:
        out["active_units"], out["posterior_mean_variance"] = active_units(mu)
        out["kl_nats"] = mean_kl_nats(mu, logvar)
        choices = torch.cat([torch.as_tensor(b.get("planted_choice", torch.full(
            (b["qpos"].shape[0],), -1))).cpu() for b in batches]).numpy()
        episodes = torch.cat([torch.as_tensor(b.get("episode", torch.zeros(
            b["qpos"].shape[0], dtype=torch.long))).cpu() for b in batches]).numpy()
        known = choices >= 0
        if known.any():
            out["planted_choice"] = choice_probe(mu.numpy()[known], choices[known],
                                                 episodes[known], seed=seed)
    return out
