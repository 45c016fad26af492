# encoder_ablation_cpu.yaml with each zoo run's FINAL checkpoint (the weights of its last step) instead of its
# best-validation one (chunked): the selection axis of issue 15, and the run of ours that
# LeRobot's (which keeps no best-validation checkpoint) compares with. The zoo holds only
# `best` so far; the finals come from re-training (deterministic per seed on an AMX CPU):
#   EXPORT="best final" scripts/train_zoo.sh      (a re-trained best must match zoo/README.md's sha256)
name: encoder_ablation_cpu_final
task: transfer_cube
pose_suite: config/poses/transfer_cube_50.yaml
sim_config: config/sim_cpu.yaml
record_images: every_k
record_every_k: 20
image_period_steps: 20     # render only the frames the chunked queries and the bags read
arms:
  - name: with_encoder
    policy: act
    execution: chunked
    checkpoints: {0: zoo/cpu_encoder_s0/final, 1: zoo/cpu_encoder_s1/final, 2: zoo/cpu_encoder_s2/final}
  - name: without_encoder
    policy: act
    execution: chunked
    checkpoints: {0: zoo/cpu_no_encoder_s0/final, 1: zoo/cpu_no_encoder_s1/final, 2: zoo/cpu_no_encoder_s2/final}
compare: [with_encoder, without_encoder]
