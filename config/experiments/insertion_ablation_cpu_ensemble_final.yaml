# insertion_ablation_cpu_ensemble.yaml with each run's FINAL checkpoint instead of its
# best-validation one (issue 15's selection axis, temporal ensembling).
name: insertion_ablation_cpu_ensemble_final
task: insertion
pose_suite: config/poses/insertion_50.yaml
sim_config: config/sim_cpu.yaml
record_images: every_k
record_every_k: 20
arms:
  - name: with_encoder
    policy: act
    execution: temporal_ensemble
    ensemble_k: 0.01
    checkpoints: {0: zoo/cpu_insertion_encoder_s0/final, 1: zoo/cpu_insertion_encoder_s1/final, 2: zoo/cpu_insertion_encoder_s2/final}
  - name: without_encoder
    policy: act
    execution: temporal_ensemble
    ensemble_k: 0.01
    checkpoints: {0: zoo/cpu_insertion_no_encoder_s0/final, 1: zoo/cpu_insertion_no_encoder_s1/final, 2: zoo/cpu_insertion_no_encoder_s2/final}
compare: [with_encoder, without_encoder]
