# ACT at the paper's size (tonyzhaozh/act defaults for the sim tasks). Needs a GPU to train
# at a useful rate: ~10 s per step on 2 CPU cores. Fields: see PolicyConfig in
# src/act_policy_node/act_policy_node/core/config.py.

# Robot and images
camera_names: [top]          # ACT trains on the top camera only
image_height_px: 480         # full-size frames; ResNet18 stride 32 -> 15x20 feature map
image_width_px: 640
state_dim: 14                # qpos: 2 x (6 joints, rad + gripper 0 closed..1 open)
action_dim: 14
chunk_size_steps: 100        # actions per query (control steps of 0.02 s = 2 s)

# Network
hidden_dim: 512
n_heads: 8
ff_dim: 3200
enc_layers: 4
# The original configures 7 decoder layers but returns only the FIRST layer's output
# (tonyzhaozh/act issue #25), so effectively 1 layer is trained; LeRobot sets 1 to match.
dec_layers: 1
vae_enc_layers: 4            # CVAE encoder over [CLS, qpos, a_t..a_t+99]
latent_dim: 32
dropout: 0.1
backbone: resnet18
# The paper uses ImageNet-pretrained weights, which cannot be downloaded here: give a local
# safetensors file of torchvision resnet18 weights to use them (null = from scratch).
backbone_weights: null
backbone_norm: auto          # frozen BatchNorm with pretrained weights, trainable without

# Variant and loss
variant: encoder             # encoder | no_encoder | noise
beta: 10.0                   # KL weight
free_bits_nats: 0.0          # per-dimension KL allowance (0 = off)
l1_normalization: original   # masked L1 averaged over all entries, padding included

# Optimization
lr: 1.0e-5
lr_backbone: 1.0e-5
weight_decay: 1.0e-4
batch_size: 8
bf16_autocast: false
channels_last: false

# Data and schedule
split: original              # 80/20 by permutation under split_seed
split_seed: 1
train_fraction: 0.8
num_workers: 2
steps: 10000                 # ~2000 epochs of 40 train episodes at batch 8
val_every_steps: 500         # the original validates every epoch (5 steps at 40 episodes)
val_starts_per_episode: 4
checkpoint_every_steps: 1000
seed: 0
deterministic: true
