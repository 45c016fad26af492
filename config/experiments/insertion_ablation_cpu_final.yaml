# insertion_ablation_cpu.yaml with each run's FINAL checkpoint (the weights of its last step)
# instead of its best-validation one: the selection axis of issue 15. Same poses, same arms;
# `act-eval conditions bags/insertion_ablation_cpu bags/insertion_ablation_cpu_final ...` puts
# both selections side by side. Checkpoints: EXPORT="best final" TASK=insertion STEPS=10000 scripts/train_zoo.sh
name: insertion_ablation_cpu_final
task: insertion
pose_suite: config/poses/insertion_50.yaml
sim_config: config/sim_cpu.yaml
record_images: every_k
record_every_k: 20
image_period_steps: 20     # render only the frames the chunked queries and the bags read (docs/evaluation.md)
arms:
  - name: with_encoder
    policy: act
    execution: chunked
    checkpoints: {0: zoo/cpu_insertion_encoder_s0/final, 1: zoo/cpu_insertion_encoder_s1/final, 2: zoo/cpu_insertion_encoder_s2/final}
  - name: without_encoder
    policy: act
    execution: chunked
    checkpoints: {0: zoo/cpu_insertion_no_encoder_s0/final, 1: zoo/cpu_insertion_no_encoder_s1/final, 2: zoo/cpu_insertion_no_encoder_s2/final}
compare: [with_encoder, without_encoder]
