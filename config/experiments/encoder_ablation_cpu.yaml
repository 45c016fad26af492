# The paper's question on this CPU: ACT with vs without its CVAE encoder, cpu preset, three
# training seeds each, on a shared 50-pose Transfer Cube suite, paired by seed.
# Checkpoints: the committed zoo (zoo/README.md), made by scripts/train_zoo.sh. Until all six
# are trained, run the trained seeds: act-eval run THIS.yaml --seed 0 [--seed 1] --workers 2
name: encoder_ablation_cpu
task: transfer_cube
pose_suite: config/poses/transfer_cube_50.yaml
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
