# insertion_ablation_cpu.yaml with temporal ensembling (a query every step, overlapping
# chunks averaged with weights exp(-0.01 i)): the same Insertion zoo checkpoints and 50 poses.
#   act-eval run config/experiments/insertion_ablation_cpu_ensemble.yaml --workers 2
name: insertion_ablation_cpu_ensemble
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
    checkpoints: {0: zoo/cpu_insertion_encoder_s0/best, 1: zoo/cpu_insertion_encoder_s1/best, 2: zoo/cpu_insertion_encoder_s2/best}
  - name: without_encoder
    policy: act
    execution: temporal_ensemble
    ensemble_k: 0.01
    checkpoints: {0: zoo/cpu_insertion_no_encoder_s0/best, 1: zoo/cpu_insertion_no_encoder_s1/best, 2: zoo/cpu_insertion_no_encoder_s2/best}
compare: [with_encoder, without_encoder]
