# `make demo`: the encoder ablation of encoder_ablation_cpu.yaml on the first 20 poses of the
# same shared 50-pose Transfer Cube suite (scripts/demo.sh runs it with --workers 2). Same zoo,
# same settings: its commands and rewards are the same as the full experiment's episodes of
# those poses. The one difference: the sim renders only the frames anything reads
# (image_period_steps 20: the chunked policies query at steps 0, 100, 200, 300, the bags keep
# every 20th frame), which makes an episode several times faster (docs/performance.md).
name: encoder_ablation_demo
task: transfer_cube
pose_suite: config/poses/transfer_cube_50.yaml
pose_indices: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17, 18, 19]
sim_config: config/sim_cpu.yaml
record_images: every_k
record_every_k: 20
image_period_steps: 20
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
