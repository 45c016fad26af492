# encoder_ablation_cpu_ensemble.yaml with each zoo run's FINAL checkpoint (the weights of its last step) instead of its
# best-validation one (temporal ensembling): the selection axis of issue 15, and the run of ours that
# LeRobot's (which keeps no best-validation checkpoint) compares with. The no-encoder runs'
# best validation is their last step, so their final is their best (a symlink, written by
# scripts/zoo_final_from_best.py); the encoder runs' finals come from re-training
# (deterministic per seed on an AMX CPU; the re-trained best is checked against the committed one):
#   EXPORT="best final" SEEDS="0 1 2" VARIANTS=encoder scripts/train_zoo.sh
name: encoder_ablation_cpu_ensemble_final
task: transfer_cube
pose_suite: config/poses/transfer_cube_50.yaml
sim_config: config/sim_cpu.yaml
record_images: every_k
record_every_k: 20
arms:
  - name: with_encoder
    policy: act
    execution: temporal_ensemble
    ensemble_k: 0.01
    checkpoints: {0: zoo/cpu_encoder_s0/final, 1: zoo/cpu_encoder_s1/final, 2: zoo/cpu_encoder_s2/final}
  - name: without_encoder
    policy: act
    execution: temporal_ensemble
    ensemble_k: 0.01
    checkpoints: {0: zoo/cpu_no_encoder_s0/final, 1: zoo/cpu_no_encoder_s1/final, 2: zoo/cpu_no_encoder_s2/final}
compare: [with_encoder, without_encoder]
