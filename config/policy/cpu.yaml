# A reduced ACT that trains at a useful rate on 2 CPU cores (REFERENCE section 8: 8000 steps,
# ~48 min, 19/20 successes on scripted Transfer Cube). Measured here with
# scripts/bench_policy_train.py (numbers: docs/results/policy_train_step_time.md).

# Robot and images
camera_names: [top]
image_height_px: 120         # 480x640 / 4 -> ResNet18 feature map 4x5 (20 image tokens)
image_width_px: 160
state_dim: 14
action_dim: 14
chunk_size_steps: 100

# Network: ResNet18 from scratch, its 512 channels projected by a 1x1 conv to the width
hidden_dim: 256
n_heads: 8
ff_dim: 1024
enc_layers: 4
dec_layers: 1                # the paper preset's effective depth (see paper.yaml)
vae_enc_layers: 4
latent_dim: 32
dropout: 0.1
backbone: resnet18
backbone_weights: null       # from scratch: no pretrained weights on this machine
backbone_norm: auto          # -> trainable BatchNorm when training from scratch

# Variant and loss
variant: encoder
beta: 10.0
free_bits_nats: 0.0
l1_normalization: original

# Optimization
lr: 1.0e-4                   # the original's 1e-5 assumes a pretrained backbone
lr_backbone: 1.0e-4
weight_decay: 1.0e-4
batch_size: 8
bf16_autocast: true          # on a CPU with AMX: ~30% faster steps; without native bf16 2.2x slower (docs/results/policy_train_step_time.md)
channels_last: true

# Data and schedule
split: original
split_seed: 1
train_fraction: 0.8
num_workers: 1               # 2 cores: one loads data while the other trains
steps: 8000
val_every_steps: 200
val_starts_per_episode: 4
checkpoint_every_steps: 1000
seed: 0
deterministic: true
