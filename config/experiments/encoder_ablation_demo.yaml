# `make demo`: the encoder ablation of encoder_ablation_cpu.yaml on the first 20 poses of the
# same shared 50-pose Transfer Cube suite, so that both arms x three seeds fit in ~10 minutes
# on 2 cores (scripts/demo.sh runs it with --workers 2). Same zoo, same settings: its episodes
# are the same as the full experiment's episodes of those poses.
name: encoder_ablation_demo
task: transfer_cube
pose_suite: config/poses/transfer_cube_50.yaml
pose_indices: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17, 18, 19]
sim_config: config/sim_cpu.yaml
record_images: every_k
record_every_k: 20
arms:
  - name: with_encoder
    policy: act
    execution: chunked
    checkpoints: {0: zoo/cpu_encoder_s0/best, 1: zoo/cpu_encoder_s1/best, 2: zoo/cpu_encoder_s2/best}
  - name: without_encoder
    policy: act
    execution: chunked
    checkpoints: {0: zoo/cpu_no_encoder_s0/best, 1: zoo/cpu_no_encoder_s1/best, 2: zoo/cpu_no_encoder_s2/best}
compare: [with_encoder, without_encoder]
