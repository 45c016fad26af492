# encoder_ablation_lerobot.yaml with temporal ensembling (a query every step, weights exp(-0.01 i)),
# the same LeRobot checkpoints and poses.
name: encoder_ablation_lerobot_ensemble
task: transfer_cube
pose_suite: config/poses/transfer_cube_50.yaml
sim_config: config/sim_cpu.yaml
record_images: every_k
record_every_k: 20
arms:
  - name: lerobot_with_encoder
    policy: act
    execution: temporal_ensemble
    ensemble_k: 0.01
    checkpoints: {0: zoo/lerobot_cpu_encoder_s0/final/pretrained_model, 1: zoo/lerobot_cpu_encoder_s1/final/pretrained_model, 2: zoo/lerobot_cpu_encoder_s2/final/pretrained_model}
  - name: lerobot_without_encoder
    policy: act
    execution: temporal_ensemble
    ensemble_k: 0.01
    checkpoints: {0: zoo/lerobot_cpu_no_encoder_s0/final/pretrained_model, 1: zoo/lerobot_cpu_no_encoder_s1/final/pretrained_model, 2: zoo/lerobot_cpu_no_encoder_s2/final/pretrained_model}
compare: [lerobot_with_encoder, lerobot_without_encoder]
