# The issue-3 measurement checkpoints through the harness (docs/results/policy_beta_latent_probe.md): cpu preset, CVAE
# encoder trained 2000 steps at beta 10 and at beta 0, seed 0, on data/transfer_cube_50;
# 20 poses of the shared suite, chunked execution, z = 0 at inference. The checkpoints live in
# runs/ (git-ignored): recreate them with the act-policy train commands in docs/results/policy_beta_latent_probe.md.
name: measure_cpu_beta
task: transfer_cube
pose_suite: config/poses/transfer_cube_50.yaml
pose_indices: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17, 18, 19]
sim_config: config/sim_cpu.yaml
record_images: every_k
record_every_k: 20
arms:
  - name: beta10
    policy: act
    execution: chunked
    checkpoints: {0: runs/measure_enc_beta10/best}
  - name: beta0
    policy: act
    execution: chunked
    checkpoints: {0: runs/measure_enc_beta0/best}
compare: [beta10, beta0]
