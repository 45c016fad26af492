# The encoder ablation on the second scripted task (issue 15): ACT with vs without its CVAE
# encoder, cpu preset, three training seeds each, on the shared 50-pose Insertion suite,
# chunked execution, paired by seed and pose. Checkpoints: the Insertion zoo, made by
#   EXPORT="best final" TASK=insertion STEPS=10000 scripts/train_zoo.sh   (zoo/README.md)
# Until all six are trained, run the trained seeds: act-eval run THIS.yaml --seed 0 --workers 2
name: insertion_ablation_cpu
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
    checkpoints: {0: zoo/cpu_insertion_encoder_s0/best, 1: zoo/cpu_insertion_encoder_s1/best, 2: zoo/cpu_insertion_encoder_s2/best}
  - name: without_encoder
    policy: act
    execution: chunked
    checkpoints: {0: zoo/cpu_insertion_no_encoder_s0/best, 1: zoo/cpu_insertion_no_encoder_s1/best, 2: zoo/cpu_insertion_no_encoder_s2/best}
compare: [with_encoder, without_encoder]
