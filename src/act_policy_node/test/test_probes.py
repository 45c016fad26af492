"""Latent probes on constructed cases with known answers."""
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from act_policy_node.core.probes import (active_units, choice_probe, mean_kl_nats,
                                         reconstruction_probe, run_probes)

D, K, A = 4, 6, 3


def _batches(n_batches=4, b=8, seed=0, planted=False):
    g = torch.Generator().manual_seed(seed)
    out = []
    for i in range(n_batches):
        action = torch.randn(b, K, A, generator=g)
        pad = torch.zeros(b, K, dtype=torch.bool)
        pad[:, -1] = True
        choice = torch.randint(0, 2, (b,), generator=g)
        if planted:
            action = action * 0.1 + (2.0 * choice - 1.0)[:, None, None]
        out.append({"qpos": torch.randn(b, 2, generator=g), "image": torch.zeros(b, 1, 3, 2, 2),
                    "action": action, "is_pad": pad, "planted_choice": choice,
                    "episode": torch.arange(b) + i * b})
    return out


class FakeModel:
    """encode: mu from the chunk's mean action (or constant); decode reads z[:, 0] or not."""

    def __init__(self, reads_z: bool, informative_posterior: bool, logvar=-6.0):
        self.cfg = SimpleNamespace(latent_dim=D, variant="encoder")
        self.has_encoder = True
        self.reads_z, self.informative, self.logvar = reads_z, informative_posterior, logvar

    def encode(self, qpos, actions, is_pad):
        b = qpos.shape[0]
        mu = torch.zeros(b, D)
        if self.informative:
            mu[:, 0] = actions[:, :-1].mean((1, 2))
        return mu, torch.full((b, D), self.logvar)

    def decode(self, qpos, images, z):
        b = qpos.shape[0]
        base = qpos[:, :1, None].expand(b, K, A) * 0.0
        return base + (z[:, 0, None, None] if self.reads_z else 0.0)


def test_decoder_ignoring_z_gives_zero_advantage_and_no_active_units():
    res = run_probes(FakeModel(reads_z=False, informative_posterior=False, logvar=0.0),
                     _batches())
    assert res["z_advantage_pct"] == pytest.approx(0.0, abs=1e-9)
    assert res["shuffle_advantage_pct"] == pytest.approx(0.0, abs=1e-9)
    assert res["active_units"] == 0 and res["kl_nats"] == pytest.approx(0.0)


def test_decoder_reading_an_informative_z_gives_a_clear_advantage():
    res = run_probes(FakeModel(reads_z=True, informative_posterior=True), _batches(planted=True))
    assert res["z_advantage_pct"] > 50.0
    assert res["shuffle_advantage_pct"] < res["z_advantage_pct"] - 30.0  # chunk-specific info
    assert res["active_units"] == 1
    pc = res["planted_choice"]
    assert pc["accuracy"] == pytest.approx(1.0) and pc["chance"] < 0.8


def test_probe_is_repeatable_and_uses_eval_mode():
    m = FakeModel(reads_z=True, informative_posterior=True, logvar=0.0)
    m.training, calls = True, []
    m.eval = lambda: calls.append("eval")
    m.train = lambda: calls.append("train")
    r1, r2 = reconstruction_probe(m, _batches(), seed=3), reconstruction_probe(m, _batches(), seed=3)
    assert r1["mae_sample"] == r2["mae_sample"] and calls == ["eval", "train"] * 2


def test_active_units_on_latents_of_known_variance():
    g = torch.Generator().manual_seed(0)
    stds = torch.tensor([0.0, 0.05, 0.08, 0.2, 1.0])  # variances 0, .0025, .0064, .04, 1
    mu = torch.randn(20000, 5, generator=g) * stds + 3.0
    n, var = active_units(mu)
    assert n == 2
    np.testing.assert_allclose(var, (stds ** 2).numpy(), rtol=0.05, atol=1e-4)


def test_kl_in_nats_summed_over_dims_and_averaged_over_inputs():
    mu = torch.tensor([[1.0, 1.0, 0.0], [0.0, 0.0, 0.0]])
    assert mean_kl_nats(mu, torch.zeros(2, 3)) == pytest.approx(0.5)  # (1.0 + 0) / 2
    lv = torch.log(torch.tensor([[2.0, 1.0, 1.0]]))
    assert mean_kl_nats(torch.zeros(1, 3), lv) == pytest.approx(0.5 * (2 - 1 - np.log(2)))


def test_choice_probe_is_held_out_by_episode():
    rng = np.random.default_rng(0)
    ep = np.repeat(np.arange(20), 5)
    y = ep % 2
    # Features that identify the episode but not the choice: a per-episode random code.
    codes = rng.standard_normal((20, 6))
    leaky = codes[ep]
    useful = np.c_[y + 0.1 * rng.standard_normal(100), rng.standard_normal((100, 3))]
    assert choice_probe(useful, y, ep)["accuracy"] > 0.95
    assert choice_probe(leaky, y, ep)["accuracy"] < 0.8
    assert choice_probe(useful, np.zeros(100), ep)["accuracy"] is None
    two = ep < 3  # episodes 0, 1, 2: only one episode of choice 1
    assert choice_probe(useful[two], y[two], ep[two])["accuracy"] is None
