"""Reference side of the LeRobot equivalence tests: runs INSIDE a LeRobot environment.

Imports only the standard library, numpy, torch and lerobot (never the harness), so it can
run under the separate Python that has LeRobot installed (ACT_LEROBOT_PYTHON). For every
case of a JSON spec it

1. builds a small random LeRobot ACT with LeRobot's own classes (random weights, random
   frozen-BatchNorm statistics so the backbone's normalization is not the identity, random
   dataset statistics with one state std below our 1e-2 clip),
2. saves it with LeRobot's `save_pretrained` plus its pre/post-processor pipelines (the
   `pretrained_model/` layout LeRobot's trainer writes),
3. loads it back the way LeRobot's eval does (`ACTPolicy.from_pretrained`,
   `make_pre_post_processors(cfg, pretrained_path=...)`) and runs `select_action` over the
   observations the test wrote (qpos (T, 14) float64, images per camera (T, H, W, 3) uint8,
   as .npy files), converting them as LeRobot's env code does (float32 state, image
   float32 in [0, 1] as (1, 3, H, W)),
4. writes `actions.npy` (T, action_dim) float32 and `chunk0.npy` (chunk, action_dim) (the
   unnormalized chunk of the first observation) with np.save(allow_pickle=False).

A case without `inputs_dir` only builds its checkpoint (steps 1-2).

Usage: python lerobot_reference.py SPEC.json    (spec: {"cases": [{...}, ...]}, see the test)
Prints one JSON line {"lerobot_version": ..., "torch_version": ..., "cases": [names]}.
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import torch


def _features(case):
    from lerobot.configs.types import FeatureType, PolicyFeature

    h, w = case["image_hw"]
    inputs = {"observation.state": PolicyFeature(FeatureType.STATE, (case["state_dim"],))}
    for cam in case["cameras"]:
        inputs[f"observation.images.{cam}"] = PolicyFeature(FeatureType.VISUAL, (3, h, w))
    outputs = {"action": PolicyFeature(FeatureType.ACTION, (case["action_dim"],))}
    return inputs, outputs


def _random_stats(case, gen):
    """Dataset statistics in LeRobot's layout: images (3, 1, 1), vectors (dim,)."""
    stats = {}
    sd, ad = case["state_dim"], case["action_dim"]
    std = 0.2 + torch.rand(sd, generator=gen)
    std[3] = 1e-3  # below our own 1e-2 clip: LeRobot only adds 1e-8
    stats["observation.state"] = {"mean": torch.randn(sd, generator=gen) * 0.5, "std": std,
                                  "min": -torch.ones(sd), "max": torch.ones(sd)}
    stats["action"] = {"mean": torch.randn(ad, generator=gen) * 0.5,
                       "std": 0.2 + torch.rand(ad, generator=gen),
                       "min": -torch.ones(ad), "max": torch.ones(ad)}
    for cam in case["cameras"]:
        stats[f"observation.images.{cam}"] = {
            "mean": (0.3 + 0.3 * torch.rand(3, generator=gen)).view(3, 1, 1),
            "std": (0.15 + 0.2 * torch.rand(3, generator=gen)).view(3, 1, 1),
            "min": torch.zeros(3, 1, 1), "max": torch.ones(3, 1, 1)}
    return stats


def _randomize_frozen_bn(policy, gen):
    from torchvision.ops.misc import FrozenBatchNorm2d

    for mod in policy.modules():
        if isinstance(mod, FrozenBatchNorm2d):
            n = mod.weight.numel()
            mod.weight.copy_(0.5 + torch.rand(n, generator=gen))
            mod.bias.copy_(0.2 * torch.randn(n, generator=gen))
            mod.running_mean.copy_(0.2 * torch.randn(n, generator=gen))
            mod.running_var.copy_(0.5 + torch.rand(n, generator=gen))


def build(case, folder: Path):
    """A random LeRobot ACT for `case`, saved to `folder` as LeRobot saves a checkpoint."""
    from lerobot.policies.act.configuration_act import ACTConfig
    from lerobot.policies.act.modeling_act import ACTPolicy
    from lerobot.policies.factory import make_pre_post_processors

    torch.manual_seed(case["seed"])
    gen = torch.Generator().manual_seed(case["seed"] + 1)
    inputs, outputs = _features(case)
    cfg = ACTConfig(
        input_features=inputs, output_features=outputs, device="cpu",
        chunk_size=case["chunk_size"], n_action_steps=case["n_action_steps"],
        temporal_ensemble_coeff=case.get("temporal_ensemble_coeff"),
        use_vae=case["use_vae"], pretrained_backbone_weights=None,
        dim_model=case["dim_model"], n_heads=case["n_heads"],
        dim_feedforward=case["dim_feedforward"], n_encoder_layers=case["n_encoder_layers"],
        n_decoder_layers=case["n_decoder_layers"],
        n_vae_encoder_layers=case["n_vae_encoder_layers"], latent_dim=case["latent_dim"],
        dropout=0.1)
    policy = ACTPolicy(cfg)
    with torch.no_grad():
        _randomize_frozen_bn(policy, gen)
    pre, post = make_pre_post_processors(cfg, dataset_stats=_random_stats(case, gen))
    folder.mkdir(parents=True, exist_ok=True)
    policy.save_pretrained(folder)
    pre.save_pretrained(folder)
    post.save_pretrained(folder)


def run(folder: Path, inputs: Path, out: Path):
    """LeRobot's own inference on the test's observations, from the saved folder."""
    from lerobot.policies.act.modeling_act import ACTPolicy
    from lerobot.policies.factory import make_pre_post_processors

    policy = ACTPolicy.from_pretrained(folder)
    policy.eval()
    pre, post = make_pre_post_processors(policy.config, pretrained_path=str(folder))
    qpos = np.load(inputs / "qpos.npy", allow_pickle=False)
    cams = [k.removeprefix("observation.images.") for k in policy.config.image_features]
    images = {c: np.load(inputs / f"images_{c}.npy", allow_pickle=False) for c in cams}

    def observation(t):
        obs = {"observation.state": torch.from_numpy(qpos[t]).float()}
        for c in cams:
            img = torch.from_numpy(images[c][t]).permute(2, 0, 1).contiguous()
            obs[f"observation.images.{c}"] = img.float() / 255.0  # as lerobot.envs.utils
        return obs

    with torch.no_grad():
        chunk0 = post(policy.predict_action_chunk(pre(observation(0))))[0]
        policy.reset()
        actions = [post(policy.select_action(pre(observation(t))))[0] for t in range(len(qpos))]
    out.mkdir(parents=True, exist_ok=True)
    np.save(out / "actions.npy", torch.stack(actions).numpy(), allow_pickle=False)
    np.save(out / "chunk0.npy", chunk0.numpy(), allow_pickle=False)


def main(argv):
    spec = json.loads(Path(argv[1]).read_text())
    torch.set_num_threads(int(spec.get("threads", 2)))
    names = []
    for case in spec["cases"]:
        folder = Path(case["checkpoint_dir"])
        build(case, folder)
        if case.get("inputs_dir"):  # without: only build the checkpoint (the node tests)
            run(folder, Path(case["inputs_dir"]), Path(case["out_dir"]))
        names.append(case["name"])
    import lerobot
    print(json.dumps({"lerobot_version": getattr(lerobot, "__version__", "?"),
                      "torch_version": torch.__version__, "cases": names}))


if __name__ == "__main__":
    main(sys.argv)
