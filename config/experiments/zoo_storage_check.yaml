# bf16 storage check (docs/results/zoo_bf16_storage.md; why: docs/policy.md, deviation 14):
# the zoo's bf16 exports against the float32 best checkpoints they were exported from.
# Needs the trained runs in runs/zoo/ (git-ignored):
#   act-eval run config/experiments/zoo_storage_check.yaml --workers 2
name: zoo_storage_check
task: transfer_cube
pose_suite: config/poses/transfer_cube_50.yaml
sim_config: config/sim_cpu.yaml
record_images: none
arms:
  - name: bf16_export
    policy: act
    execution: chunked
    checkpoints: {0: zoo/cpu_encoder_s0/best, 1: zoo/cpu_encoder_s1/best}
  - name: fp32_trained
    policy: act
    execution: chunked
    checkpoints: {0: runs/zoo/cpu_encoder_s0/best, 1: runs/zoo/cpu_encoder_s1/best}
compare: [bf16_export, fp32_trained]
